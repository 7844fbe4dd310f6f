"""Motions of a model: multisine and point-to-point trajectories, simulation, limit checks."""
