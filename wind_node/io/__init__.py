"""Layer 2, adapters and I/O: rosbag2 bags, serial parsers, importers, installation files (no ROS)."""
