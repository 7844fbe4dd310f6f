"""Machinery of the computation, not of the robot: generated and compiled C, thread pools, process guards, resource limits."""
