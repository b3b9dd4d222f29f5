"""Plant models of the pam-rigs rigs as plain typed Python (no rclpy), plus the sim plant node."""
