"""pytest fixtures shared by the test folders; a conftest.py imports the ones it uses:

    from ctamd_testing.fixtures import rclpy_context, ros_domain  # noqa: F401

(a conftest below the root may not set ``pytest_plugins``).
"""
from __future__ import annotations

import os

import pytest

from ctamd_runtime.network import isolate

from .domain import free_domain, release

isolate(os.environ)   # this pytest process too


@pytest.fixture
def ros_domain():
    """A free ROS domain of this test's own (leased; given back at teardown)."""
    d = free_domain()
    yield d
    release(d)


@pytest.fixture
def rclpy_context(ros_domain):
    """An initialised rclpy Context in :func:`ros_domain`, shut down at teardown."""
    rclpy = pytest.importorskip('rclpy')
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)
