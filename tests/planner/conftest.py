"""Fixtures for the planner node tests (planner_node as a real process).

Process handling is the suite's shared harness, tests/sim/nodeproc.py:
NodeProcess (SIGINT → SIGTERM, by PID), ros_env (LOCALHOST discovery, this
test's ROS_DOMAIN_ID), unique_domain_id, spin_until.

Solving is kept cheap: the node runs with a small Nelder–Mead budget and starts
from a pre-solved cache of its speed grid (solved here in-process once, kept in
$CTAMD_PLANNER_TEST_CACHE or $TMPDIR/ctamd_planner_test_cache; entries are keyed
by the planner sources and model, so a changed planner never reuses them) that
is copied for each node, so the "uncached" speeds of one run stay uncached.
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


sys.path.append(str(REPO / 'tests' / 'sim'))    # appended: this folder's own conftest wins
from nodeproc import NodeProcess, ros_env, spin_until, unique_domain_id  # noqa: E402,F401

NODE_BUDGET = 1500              # Nelder–Mead evaluations in the node tests (≈ 2–4 s a solve)
GRID = (3000.0, 6000.0)         # pre-solved speeds
REFERENCE_TIME_LIMIT = 3.0      # s, the node's reference confirmation (infeasible cases)


def fixture_cache_dir() -> Path:
    base = os.environ.get('CTAMD_PLANNER_TEST_CACHE') or os.path.join(tempfile.gettempdir(),
                                                                      'ctamd_planner_test_cache')
    return Path(base) / f'budget{NODE_BUDGET}'


@pytest.fixture(scope='session')
def presolved_cache():
    """A cache folder holding the GRID speeds, both directions, solved with NODE_BUDGET."""
    from ctamd_planner.cache import PlanCache
    from ctamd_planner.service import PlannerService, ServiceConfig
    d = fixture_cache_dir()
    svc = PlannerService(None, PlanCache(d), ServiceConfig(max_evaluations=NODE_BUDGET))
    t0 = time.monotonic()
    for job in svc.grid_jobs(GRID):
        if svc.lookup(job) is None:
            svc.solve(job)
    print(f'\n[planner tests] pre-solved cache {d} ready in {time.monotonic() - t0:.1f} s')
    return d


@pytest.fixture(scope='session')
def have_ros():
    pytest.importorskip('rclpy')
    pytest.importorskip('ctamd_interfaces.srv')
    exe = REPO / 'ros_ws' / 'install' / 'ctamd_planner' / 'lib' / 'ctamd_planner' / 'planner_node'
    if not exe.is_file():
        pytest.skip(f'{exe} is not built (bash scripts/setup.sh)')
    return exe


def copy_cache(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, dirs_exist_ok=True)
    return dst


class Client:
    """An in-test rclpy node calling plan_trajectory with call_async + spin_once loops."""

    def __init__(self, domain_id: int, name='planner_test_client'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from ctamd_interfaces.srv import PlanTrajectory
        self.rclpy = rclpy
        self.srv_type = PlanTrajectory
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        # deeper than the default KEEP_LAST 10, so a burst of 100 requests (and their answers) is kept
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=256, reliability=ReliabilityPolicy.RELIABLE)
        self.cli = self.node.create_client(PlanTrajectory, 'plan_trajectory', qos_profile=qos)

    def spin_until(self, pred, timeout: float, step: float = 0.02) -> bool:
        return spin_until(self.ex, pred, timeout, step)

    def wait_for_service(self, timeout=30.0) -> bool:
        return self.spin_until(self.cli.service_is_ready, timeout, 0.1)

    def request(self, **fields):
        r = self.srv_type.Request()
        r.valve_kind, r.direction = 'intake', 'open'
        for k, v in fields.items():
            setattr(r, k, v)
        return r

    def send(self, **fields):
        return self.cli.call_async(self.request(**fields))

    def call(self, timeout=120.0, **fields):
        f = self.send(**fields)
        assert self.spin_until(f.done, timeout), f'no answer within {timeout} s to {fields}'
        return f.result()

    def close(self):
        try:
            self.ex.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.ctx)


def write_params(path: Path, planner: dict, shared: dict | None = None) -> Path:
    import yaml
    doc = {'planner': {'ros__parameters': planner}}
    if shared:
        doc = {'/**': {'ros__parameters': shared}, **doc}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
