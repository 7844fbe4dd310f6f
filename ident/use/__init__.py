"""Using an identified model: validation, feedforward torques, motor sizing, export."""
