"""Write every node's params YAML and README parameter table from its schema.

    python -m ctamd_runtime.gen_params           # rewrite the generated files
    python -m ctamd_runtime.gen_params --check   # exit 1 and list the stale ones

:data:`NODES` is the one list of nodes with a schema.  For each it writes
``ros_ws/src/<package>/<yaml>`` (the node's section with every default and a
comment per key) and replaces the table between ``<!-- params:<node> begin -->``
and ``<!-- params:<node> end -->`` in the package README.  A test fails when a
committed file differs from what this generates, so edit the schema, never
the generated text.  To add a node: put its ``SCHEMA`` in a module of its
package, add a :class:`NodeParams` line here, add the two markers to the README
and run this once.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from .schema import SHARED, Schema

SRC = Path(__file__).resolve().parents[2]      # ros_ws/src (the source tree, also under --symlink-install)


@dataclass(frozen=True)
class NodeParams:
    node: str              # node name = executable = its params-file section (engine YAML too) and README marker
    schema: str            # 'module:ATTRIBUTE' of its Schema
    package: str           # package folder under ros_ws/src
    yaml: str              # the generated params file, relative to the package
    run: str               # how to run it with that file (a comment in the YAML)
    readme: str = 'README.md'

    def load(self) -> Schema:
        module, _, attr = self.schema.partition(':')
        return getattr(importlib.import_module(module), attr)


NODES: tuple[NodeParams, ...] = (
    NodeParams('sim', 'ctamd_sim.parameters:SCHEMA', 'ctamd_sim', 'config/sim.yaml',
               'ros2 run ctamd_sim sim --ros-args --params-file config/sim.yaml'),
    NodeParams('recorder', 'ctamd_bringup.parameters:RECORDER', 'ctamd_bringup', 'config/recorder.yaml',
               'ros2 run ctamd_bringup recorder --ros-args --params-file config/recorder.yaml'),
    NodeParams('speed_profile', 'ctamd_bringup.parameters:SPEED_PROFILE', 'ctamd_bringup',
               'config/speed_profile.yaml',
               'ros2 run ctamd_bringup speed_profile --ros-args --params-file config/speed_profile.yaml'),
    NodeParams('planner', 'ctamd_planner.parameters:SCHEMA', 'ctamd_planner', 'config/planner.yaml',
               'ros2 run ctamd_planner planner --ros-args --params-file config/planner.yaml'),
    NodeParams('driver', 'ctamd_driver.parameters:SCHEMA', 'ctamd_driver', 'config/driver.yaml',
               'ros2 run ctamd_driver driver --ros-args --params-file config/driver.yaml'),
    NodeParams('composed', 'ctamd_bringup.composed_params:COMPOSED', 'ctamd_bringup', 'config/composed.yaml',
               'ros2 run ctamd_bringup composed --ros-args --params-file config/composed.yaml'),
)

ENGINE_YAML = 'ctamd_bringup/config/engine.yaml'
SHARED_README = ('ctamd_runtime/README.md', 'shared')     # the suite-wide keys' table, written once


def yaml_text(n: NodeParams) -> str:
    header = (f'{n.node} parameters: every key with its default and what it means.\n'
              f'GENERATED from {n.schema} by `python -m ctamd_runtime.gen_params`: edit the schema, not this file.\n'
              f'  {n.run}\n'
              'use_sim_time, control_rate_hz, model_file and model.* are the suite-wide keys: the engine YAML\n'
              '(ctamd_bringup/config/engine.yaml) sets them once for every node in its /** section.\n'
              'Read-only keys are read once at start-up; (live) keys can be changed with ros2 param set.')
    return n.load().to_yaml(n.node, header=header)


SHARED_NOTE = ('\nPlus the suite-wide keys `use_sim_time`, `control_rate_hz`, `model_file` and `model.*`, '
               'read the same way by every node: see [ctamd_runtime](../ctamd_runtime/README.md#parameters).\n')


def _markers(node: str) -> tuple[str, str]:
    return f'<!-- params:{node} begin -->', f'<!-- params:{node} end -->'


def replace_table(text: str, key: str, table: str, source: str, where: str) -> str:
    """``text`` with the table between the ``key`` markers replaced by ``table``."""
    begin, end = _markers(key)
    pat = re.compile(re.escape(begin) + r'.*?' + re.escape(end), re.S)
    if not pat.search(text):
        raise ValueError(f'{where}: add the markers {begin} and {end} where the table goes')
    note = f'<!-- generated from {source} by `python -m ctamd_runtime.gen_params`; edit the schema, not this table -->\n'
    return pat.sub(lambda _m: f'{begin}\n{note}{table}{end}', text, count=1)


def generated(src: Path = SRC) -> dict[Path, str]:
    """{path: the text it must hold} for every generated file."""
    out: dict[Path, str] = {}

    def table(path: Path, key: str, md: str, source: str):
        out[path] = replace_table(out.get(path) or path.read_text(), key, md, source, str(path))

    rel, key = SHARED_README
    table(src / rel, key, SHARED.to_markdown(), 'ctamd_runtime.schema:SHARED')
    for n in NODES:
        out[src / n.package / n.yaml] = yaml_text(n)
        md = n.load().to_markdown(exclude=SHARED)
        table(src / n.package / n.readme, n.node, md + SHARED_NOTE, n.schema)
    return out


def stale(src: Path = SRC) -> list[Path]:
    """The generated files whose committed text differs from the schema's."""
    return [p for p, text in generated(src).items() if not p.is_file() or p.read_text() != text]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--check', action='store_true', help='only report stale files (exit 1 if any)')
    ap.add_argument('--src', type=Path, default=SRC, help='the ros_ws/src folder (default: this source tree)')
    a = ap.parse_args(argv)
    if a.check:
        bad = stale(a.src)
        for p in bad:
            print(f'stale: {p}  (run python -m ctamd_runtime.gen_params)')
        return 1 if bad else 0
    for p, text in generated(a.src).items():
        if not p.is_file() or p.read_text() != text:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text)
            print(f'wrote {p}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
