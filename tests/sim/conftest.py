"""Fixtures for the node tests; the process helpers live in nodeproc.py."""
import pytest

from nodeproc import unique_domain_id


@pytest.fixture
def ros_domain():
    return unique_domain_id()


@pytest.fixture
def rclpy_context(ros_domain):
    rclpy = pytest.importorskip('rclpy')
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)
