"""Process helpers for the driver node tests (driver + sim + planner as real processes).

Every process gets the loopback DDS profile (ros_env) and this run's
ROS_DOMAIN_ID (scripts/test.sh picks a free one; otherwise a free one is
chosen here).  Processes are ctamd_testing's NodeProcess, stopped by PID with
SIGINT, then SIGTERM (SIGKILL only if both are ignored); the test's own node is
an :class:`Observer` on ctamd_testing's rclpy harness.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from ctamd_testing import process
from ctamd_testing.diagnostics import value
from ctamd_testing.domain import free_domain
from ctamd_testing.plans import planner_cache  # noqa: F401


@pytest.fixture(scope='session')
def ros_env():
    pytest.importorskip('rclpy')
    pytest.importorskip('ctamd_interfaces.msg')
    domain = int(os.environ.get('ROS_DOMAIN_ID') or free_domain())
    os.environ['ROS_DOMAIN_ID'] = str(domain)          # this (test) process too
    return process.ros_env(domain)


def executable(package: str, exe: str, module: str | None = None) -> str | None:
    """install/<pkg>/lib/<pkg>/<exe> as `ros2 run` would find it, else None (also when
    its console script's module does not import yet)."""
    p = process.find_executable(package, exe, module)
    return None if p is None else str(p)


@pytest.fixture
def procs(ros_env, tmp_path):
    """start(name, argv) -> NodeProcess; every started process is stopped at teardown (reverse order)."""
    started: list = []

    def start(name, argv, extra_env=None):
        pr = process.NodeProcess(argv, {**ros_env, **(extra_env or {})}, Path(tmp_path) / f'{name}.log', name=name)
        started.append(pr.start())
        return pr
    start.started = started
    start.log_dir = tmp_path
    yield start
    for pr in reversed(started):
        pr.stop()


def ros_args(params: dict) -> list[str]:
    out = []
    for k, v in params.items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        elif isinstance(v, (list, tuple)):
            v = '[' + ','.join(repr(x) if isinstance(x, str) else str(x) for x in v) + ']'
        out += ['-p', f'{k}:={v}']
    return out


class Observer:
    """The test's own ROS node: speed commands out; events, diagnostics, states in."""

    def __init__(self):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from ctamd_interfaces.msg import EngineCommand, EngineState, ValveEvent
        from ctamd_runtime.run import ENGINE_COMMAND_QOS
        from ctamd_testing.ros import RosHarness
        from std_srvs.srv import SetBool, Trigger
        self.ros = RosHarness('driver_node_test')           # in ROS_DOMAIN_ID (the ros_env fixture)
        self.node = self.ros.node
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50,
                         durability=DurabilityPolicy.VOLATILE)
        self.EngineCommand = EngineCommand
        self.pub = self.ros.publisher(EngineCommand, 'engine/command', ENGINE_COMMAND_QOS)
        self.events = self.ros.collect(ValveEvent, 'valve_events', 200)
        self.engine = None
        self.ros.subscribe(EngineState, 'engine/state', self._on_engine, qos)
        self._diag = self.ros.diagnostics()
        self.reset = self.ros.client(Trigger, '/driver/reset_faults')
        self.enable = self.ros.client(SetBool, '/driver/enable')
        self.Trigger, self.SetBool = Trigger, SetBool

    def _on_engine(self, m):
        self.engine = m

    def _status(self, part: str) -> dict:
        """The newest fields of the diagnostics status whose name holds ``part``."""
        return next((d for name, d in reversed(self._diag.items()) if part in name), {})

    @property
    def diag(self) -> dict:
        return self._status('valve driver')

    @property
    def sim_diag(self) -> dict:
        return self._status('ctamd_sim')

    def spin(self, seconds):
        self.ros.spin(seconds)

    def command(self, rpm):
        self.pub.publish(self.EngineCommand(speed_rpm=float(rpm)))

    def wait(self, cond, timeout, what, poll=0.1, procs=()):
        """Spin ``poll`` s at a time until cond() (which may act, e.g. re-send a command) holds."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.spin(poll)
            if cond():
                return
            for p in procs:
                assert p.alive(), f'{p.name} died:\n{p.log()[-3000:]}'
        raise AssertionError(f'timed out after {timeout} s waiting for {what}; diag {self.diag}')

    def call(self, client, req, timeout=10.0):
        return self.ros.call(client, req, timeout)

    def close(self):
        self.ros.close()


def have_plans(diag: dict, rpm: float) -> bool:
    """The driver holds plans made for (about) this speed for both kinds and directions
    (its 'plans' diagnostics key: kind/direction -> speeds)."""
    plans = value(diag.get('plans', '{}'))
    return isinstance(plans, dict) and all(
        any(abs(s - rpm) <= 50.0 for s in plans.get(f'{k}/{d}', []))
        for k in ('intake', 'exhaust') for d in ('open', 'close'))
