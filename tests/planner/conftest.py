"""Fixtures for the planner node tests (the planner executable as a real process).

Processes, domains and the rclpy harness are ctamd_testing's: NodeProcess
(SIGINT → SIGTERM, by PID), ros_env (DDS on loopback, this test's
ROS_DOMAIN_ID), unique_domain_id (a free, leased domain), RosHarness.

Solving is kept cheap: the node runs with a small Nelder–Mead budget and starts
from a pre-solved cache of its speed grid (ctamd_testing.plans.presolved: solved
here in-process once and kept between runs; entries are keyed by the planner
sources and model, so a changed planner never reuses them) that is copied for
each node, so the "uncached" speeds of one run stay uncached.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from ctamd_testing.domain import free_domain as unique_domain_id  # noqa: F401
from ctamd_testing.plans import presolved
from ctamd_testing.process import NodeProcess, find_executable, ros_env  # noqa: F401

NODE_BUDGET = 1500              # Nelder–Mead evaluations in the node tests (≈ 2–4 s a solve)
GRID = (3000.0, 6000.0)         # pre-solved speeds
REFERENCE_TIME_LIMIT = 3.0      # s, the node's reference confirmation (infeasible cases)


@pytest.fixture(scope='session')
def presolved_cache():
    """A cache folder holding the GRID speeds, both directions, solved with NODE_BUDGET."""
    t0 = time.monotonic()
    d = presolved(GRID, NODE_BUDGET)
    print(f'\n[planner tests] pre-solved cache {d} ready in {time.monotonic() - t0:.1f} s')
    return d


@pytest.fixture(scope='session')
def have_ros():
    pytest.importorskip('rclpy')
    pytest.importorskip('ctamd_interfaces.srv')
    exe = find_executable('ctamd_planner', 'planner')
    if exe is None:
        pytest.skip('ctamd_planner planner is not installed (bash scripts/setup.sh)')
    return exe


def copy_cache(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, dirs_exist_ok=True)
    return dst


class Client:
    """An in-test rclpy node (ctamd_testing's RosHarness) calling plan_trajectory."""

    def __init__(self, domain_id: int, name='planner_test_client'):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from ctamd_interfaces.srv import PlanTrajectory
        from ctamd_testing.ros import RosHarness
        self.srv_type = PlanTrajectory
        self.ros = RosHarness(name, domain_id)
        self.node = self.ros.node
        # deeper than the default KEEP_LAST 10, so a burst of 100 requests (and their answers) is kept
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=256, reliability=ReliabilityPolicy.RELIABLE)
        self.cli = self.ros.client(PlanTrajectory, '/planner/plan_trajectory', qos)

    def spin_until(self, pred, timeout: float, step: float = 0.02) -> bool:
        return self.ros.spin_until(pred, timeout, step)

    def wait_for_service(self, timeout=30.0) -> bool:
        return self.ros.wait_for_service(self.cli, timeout)

    def request(self, **fields):
        r = self.srv_type.Request()
        r.valve_kind, r.direction = 'intake', 'open'
        for k, v in fields.items():
            setattr(r, k, v)
        return r

    def send(self, **fields):
        return self.ros.send(self.cli, self.request(**fields))

    def call(self, timeout=120.0, **fields):
        f = self.send(**fields)
        assert self.spin_until(f.done, timeout), f'no answer within {timeout} s to {fields}'
        return f.result()

    def close(self):
        self.ros.close()


def write_params(path: Path, planner: dict, shared: dict | None = None) -> Path:
    import yaml
    doc = {'planner': {'ros__parameters': planner}}
    if shared:
        doc = {'/**': {'ros__parameters': shared}, **doc}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
