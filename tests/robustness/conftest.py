"""Fixtures for the robustness tests; the process helpers and the rclpy harness are ctamd_testing's."""
from ctamd_testing.fixtures import rclpy_context, ros_domain  # noqa: F401
