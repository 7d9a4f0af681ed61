"""What engine.launch.py does with its arguments, as plain functions (no launch import).

``ros2 launch`` is not on every machine (not on the test machine): the launch
file's OpaqueFunction only maps :func:`launch_run`'s NodeSpecs to launch_ros
Nodes, so its logic is testable without launch.

* ``record`` and ``composed`` must be booleans (``maybe`` is an error, not false).
* The default bag is ``bags/run_<YYYYmmdd_HHMMSS>``, as documented.
* The run's derived YAML is written to a temporary folder that is removed when
  the launch process exits (every node has read it at its start by then).
"""
from __future__ import annotations

import atexit
import shutil
import tempfile
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from .profile import SpeedProfile
from .suite import NodeSpec, default_params_file, suite_nodes, write_run_params

TRUE, FALSE = ('true', '1', 'yes', 'on'), ('false', '0', 'no', 'off')


class LaunchArgumentError(ValueError):
    """A launch argument with a value it cannot take (launch reports it and starts nothing)."""


def parse_bool(name: str, text: str) -> bool:
    t = str(text).strip().lower()
    if t in TRUE:
        return True
    if t in FALSE:
        return False
    raise LaunchArgumentError(f'{name}:={text!r} must be true or false')


def default_bag(now: datetime | None = None) -> str:
    return 'bags/run_' + (now or datetime.now()).strftime('%Y%m%d_%H%M%S')


@dataclass(frozen=True)
class LaunchRun:
    params: Path              # the run's YAML, every node's --params-file and model_file
    nodes: list[NodeSpec]


def launch_run(arg: dict[str, str]) -> LaunchRun:
    """The nodes and YAML of one launch, from its arguments (strings, as launch performs them)."""
    record = parse_bool('record', arg.get('record', 'false'))
    profile = arg.get('profile') or None
    initial = SpeedProfile.load(profile).speed(0.0) if profile else None
    run_dir = Path(tempfile.mkdtemp(prefix='ctamd_launch_'))
    atexit.register(shutil.rmtree, run_dir, ignore_errors=True)
    params = write_run_params(arg.get('params') or default_params_file(), run_dir / 'engine.yaml',
                              method=arg.get('method') or None, topology=arg.get('topology') or None,
                              initial_rpm=initial)
    bag = (arg.get('bag') or default_bag()) if record else None
    composed = parse_bool('composed', arg.get('composed', 'false'))
    return LaunchRun(params, suite_nodes(profile=profile, bag_path=bag, composed=composed))
