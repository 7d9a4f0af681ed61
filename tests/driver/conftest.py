"""Process helpers for the driver node tests (driver + sim + planner as real processes).

Every process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and this run's
ROS_DOMAIN_ID (scripts/test.sh picks a free one; otherwise one is derived from
the pid).  Processes start in their own session and are stopped by PID with
SIGINT, then SIGTERM (SIGKILL only if both are ignored).
NOTE: tests/sim/conftest.py (the sim engineer's) has a similar helper; the two
should be merged into one tests/conftest.py.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def _busy(domain_id: int) -> bool:
    """Some DDS participant binds a port of this domain (7400 + 250·D ... +249)."""
    lo = 7400 + 250 * domain_id
    for f in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            for ln in Path(f).read_text().splitlines()[1:]:
                parts = ln.split()
                if len(parts) > 1 and lo <= int(parts[1].rsplit(':', 1)[1], 16) < lo + 250:
                    return True
        except OSError:
            pass
    return False


def _domain_id() -> int:
    env = os.environ.get('ROS_DOMAIN_ID')
    if env:
        return int(env)
    for i in range(100):                 # 102..201, clear of test.sh's 1..101
        d = 102 + (os.getpid() + i) % 100
        if not _busy(d):
            return d
    return 102 + os.getpid() % 100


@pytest.fixture(scope='session')
def ros_env():
    pytest.importorskip('rclpy')
    pytest.importorskip('ctamd_interfaces.msg')
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(_domain_id())
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'    # this (test) process too
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    return env


def executable(package: str, exe: str, module: str | None = None) -> str | None:
    """install/<pkg>/lib/<pkg>/<exe> as `ros2 run` would find it, else None.

    Also None when the entry point's module (default <pkg>.<exe>) does not
    import yet — a declared-but-unwritten node.
    """
    import importlib.util
    try:
        from ament_index_python.packages import get_package_prefix
        p = Path(get_package_prefix(package)) / 'lib' / package / exe
        if not p.exists():
            return None
        if importlib.util.find_spec(module or f'{package}.{exe}') is None:
            return None
        return str(p)
    except Exception:
        return None


class Proc:
    def __init__(self, name, argv, env, log_dir):
        self.name = name
        self.log_path = Path(log_dir) / f'{name}.log'
        self.log = open(self.log_path, 'w')
        self.p = subprocess.Popen(argv, env=env, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True,
                                  cwd=str(ROOT))

    @property
    def pid(self):
        return self.p.pid

    def alive(self):
        return self.p.poll() is None

    def stop(self, timeout=8.0) -> int:
        """SIGINT, then SIGTERM, then (last resort) SIGKILL — to this PID only."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 4.0), (signal.SIGKILL, 2.0)):
            if self.p.poll() is not None:
                break
            try:
                os.kill(self.p.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.p.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        if not self.log.closed:
            self.log.close()
        return self.p.returncode

    def text(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text(errors='replace')


@pytest.fixture
def procs(ros_env, tmp_path):
    """start(name, argv) -> Proc; every started process is stopped at teardown (reverse order)."""
    started: list[Proc] = []

    def start(name, argv, extra_env=None):
        env = dict(ros_env)
        env.update(extra_env or {})
        pr = Proc(name, argv, env, tmp_path)
        started.append(pr)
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
