"""What a fit says to a person: parameter tables and figures."""
