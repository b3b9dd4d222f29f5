"""Control laws as plain typed Python (no rclpy), the regulator driver core, references, and their nodes."""
