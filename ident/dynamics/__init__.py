"""Dynamics linear in the parameters: Newton-Euler derivation, the regressor, base parameters, closed chains."""
