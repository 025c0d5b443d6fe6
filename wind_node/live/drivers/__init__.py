"""The serial drivers' rclpy nodes (parsers in wind_node.io.parsers)."""
