"""The camera-to-robot frame: its estimation, its input files, and the design of calibration poses."""
