"""Process helpers for the driver node tests (driver + sim + planner as real processes).

Every process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and this run's
ROS_DOMAIN_ID (scripts/test.sh picks a free one; otherwise a free one is
chosen here).  Processes are the suite's NodeProcess (tests/sim/nodeproc.py),
stopped by PID with SIGINT, then SIGTERM (SIGKILL only if both are ignored).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
sys.path.append(str(ROOT / 'tests' / 'sim'))    # appended: this folder's own conftest wins
import nodeproc  # noqa: E402


@pytest.fixture(scope='session')
def ros_env():
    pytest.importorskip('rclpy')
    pytest.importorskip('ctamd_interfaces.msg')
    domain = int(os.environ.get('ROS_DOMAIN_ID') or nodeproc.unique_domain_id())
    os.environ['ROS_DOMAIN_ID'] = str(domain)          # this (test) process too
    return nodeproc.ros_env(domain)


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


@pytest.fixture
def procs(ros_env, tmp_path):
    """start(name, argv) -> NodeProcess; every started process is stopped at teardown (reverse order)."""
    started: list = []

    def start(name, argv, extra_env=None):
        pr = nodeproc.NodeProcess(argv, {**ros_env, **(extra_env or {})}, Path(tmp_path) / f'{name}.log')
        pr.name = name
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
