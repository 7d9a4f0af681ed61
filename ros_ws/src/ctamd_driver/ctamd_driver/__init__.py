"""CTAMD valve driver: scheduling, tracking, learning and supervision (core imports no rclpy)."""
