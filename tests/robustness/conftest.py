"""Hostile inputs and real-client signal sequences against real node processes (issue 12).

The process helpers and the rclpy harness are ctamd_testing's."""
import pytest

pytest.importorskip('rclpy')
pytest.importorskip('ctamd_interfaces.msg')

from ctamd_testing.fixtures import rclpy_context, ros_domain  # noqa: E402,F401


@pytest.fixture
def ros(ros_domain):  # noqa: F811
    from ctamd_testing.ros import RosHarness
    with RosHarness('robustness_test', ros_domain) as h:
        yield h
