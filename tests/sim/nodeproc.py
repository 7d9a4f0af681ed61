"""Helpers for tests that run ROS 2 nodes as real processes (generic; may move to a shared place).

- :func:`ros_env` — an environment for a node subprocess: discovery confined to
  localhost (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and the test's own
  ROS_DOMAIN_ID, so concurrent runs never cross-talk.
- :class:`NodeProcess` — start a node (``ros2 run``-style installed executable
  or ``python -m module``), log to a file, stop it with SIGINT → SIGTERM →
  SIGKILL with timeouts (a SIGKILLed Fast DDS participant leaves shared-memory
  segments behind, so SIGKILL is the last resort), by its own PID only.
- :func:`unique_domain_id` — a free domain (no bound Fast DDS port), per test.
- :func:`spin_until` — spin_once until a predicate holds (no spin_until_future_complete).

conftest.py adds the fixtures ``ros_domain`` and ``rclpy_context``.  Import
these helpers as ``from nodeproc import ...`` (a unique module name, so test
folders with their own conftest.py never clash).

Run with the ROS environment sourced (``source scripts/env.sh``); without rclpy
or ctamd_interfaces the node tests are skipped.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # this pytest process too

_domain_counter = itertools.count()


def _bound_udp_ports() -> set[int]:
    ports = set()
    for f in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            lines = Path(f).read_text().splitlines()[1:]
        except OSError:
            continue
        for ln in lines:
            parts = ln.split()
            if len(parts) > 1:
                ports.add(int(parts[1].rsplit(':', 1)[1], 16))
    return ports


def domain_busy(domain_id: int, ports: set[int] | None = None) -> bool:
    """True if some DDS participant already binds a port of this domain (7400 + 250·D ... +249)."""
    ports = _bound_udp_ports() if ports is None else ports
    lo = 7400 + 250 * domain_id
    return any(lo <= p < lo + 250 for p in ports)


def unique_domain_id() -> int:
    """A free domain id in [1, 101], different for each test of this run (and from other runs)."""
    ports = _bound_udp_ports()
    base = os.getpid() * 7 + next(_domain_counter) * 13
    for i in range(101):
        d = 1 + (base + 37 * i) % 101
        if not domain_busy(d, ports) and str(d) != os.environ.get('ROS_DOMAIN_ID'):
            return d
    return 1 + base % 101


def ros_env(domain_id: int, extra: dict | None = None) -> dict:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    env.update(extra or {})
    return env


def node_command(package: str, executable: str, module: str | None = None) -> list[str]:
    """The installed executable (ros_ws/install/PKG/lib/PKG/EXE) if built, else ``python -m module``."""
    exe = REPO / 'ros_ws' / 'install' / package / 'lib' / package / executable
    if exe.is_file() and os.access(exe, os.X_OK):
        return [str(exe)]
    if module is None:
        raise FileNotFoundError(f'{exe} is not built and no module fallback was given')
    return [sys.executable, '-m', module]


class NodeProcess:
    """One node subprocess; use as a context manager or call start()/stop()."""

    def __init__(self, cmd: list[str], env: dict, log_path: Path, ros_args: list[str] | None = None):
        self.cmd = list(cmd) + (['--ros-args', *ros_args] if ros_args else [])
        self.env = env
        self.log_path = Path(log_path)
        self.proc: subprocess.Popen | None = None
        self._log = None

    def start(self) -> 'NodeProcess':
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(self.cmd, env=self.env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, sigint_timeout: float = 10.0, sigterm_timeout: float = 5.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL — each to this process's PID only."""
        p = self.proc
        if p is None:
            return None
        try:
            for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                                 (signal.SIGKILL, 5.0)):
                if p.poll() is not None:
                    break
                p.send_signal(sig)
                try:
                    p.wait(timeout)
                except subprocess.TimeoutExpired:
                    continue
            return p.returncode
        finally:
            if self._log:
                self._log.close()
                self._log = None

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors='replace')
        except OSError:
            return ''

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def spin_until(executor, predicate, timeout: float, step: float = 0.05) -> bool:
    """spin_once until predicate() is true or timeout (wall s) passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return predicate()
