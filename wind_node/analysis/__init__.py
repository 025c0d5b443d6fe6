"""Layer 3, offline science on numpy columns: the simulator, the in-flight calibration, the diagnosis (no ROS)."""
