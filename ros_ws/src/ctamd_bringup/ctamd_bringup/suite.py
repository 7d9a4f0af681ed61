"""The suite's node list, in one place for the launch file and the supervisor.

Both ``launch/engine.launch.py`` and :mod:`ctamd_bringup.engine` build their
processes from :func:`suite_nodes`, so the two cannot drift apart.  Run options
that change the model (the drive topology) or the plans (optimised or
baseline) are written into a derived copy of the engine YAML by
:func:`write_run_params`, and every node gets that one file.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ctamd_model import TOPOLOGIES

METHODS = ('nelder_mead', 'baseline', 'reference')

# Topics the recorder takes by default (relative names, resolved in the
# suite's namespace).  /clock is left out: every message is stamped.  Their
# types: ctamd_bringup.recording.TOPIC_TYPES.
RECORDED_TOPICS = (
    'actuator/state', 'actuator/command', 'engine/state', 'engine/command',
    'valve_events', 'controller_state', 'planned_trajectory', 'joint_states', '/diagnostics',
)


@dataclass(frozen=True)
class NodeSpec:
    name: str                 # ROS node name
    package: str
    executable: str
    required: bool = True     # the run stops if a required node dies
    parameters: dict = field(default_factory=dict)   # -p overrides on top of the params file
    ready_log: str = ''       # regex of the log line after which the next node may start ('' = at once)

    def ros_args(self, params_file: str | None) -> list[str]:
        args = ['--ros-args', '-r', f'__node:={self.name}']
        if params_file:
            args += ['--params-file', str(params_file)]
        for k, v in self.parameters.items():
            args += ['-p', f'{k}:={_param_literal(v)}']
        return args


def _param_literal(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(_param_literal(x) if not isinstance(x, str) else repr(x) for x in v) + ']'
    return str(v)


def suite_nodes(*, profile: str | None = None, bag_path: str | None = None,
                topics=RECORDED_TOPICS, composed: bool = False) -> list[NodeSpec]:
    """Nodes in start order: recorder first (so it misses nothing), profile last.

    ``composed``: the composed engine (the driver's control law and the sim in one process and
    one loop, ctamd_bringup.composed_node) in place of the sim and driver pair in lock-step.
    """
    nodes = []
    if bag_path:
        nodes.append(NodeSpec('recorder', 'ctamd_bringup', 'recorder', required=True,
                              parameters={'bag_path': str(bag_path), 'topics': list(topics)},
                              ready_log=r'recording \d+ topics'))
    nodes += [
        # The driver keeps the engine running on cached plans if the planner dies.
        # The engine starts once the planner has its speed grid solved (or cached),
        # so the first events already have plans.
        NodeSpec('planner', 'ctamd_planner', 'planner', required=False, ready_log=r'presolve done'),
    ]
    if composed:
        # Its time runs only once the recorder listens: no step is lost.
        nodes.append(NodeSpec('composed', 'ctamd_bringup', 'composed',
                              parameters={'wait_for_subscribers': 1} if bag_path else {}))
    else:
        nodes += [
            # Lock-step starts only once the recorder listens too: no step is lost.
            NodeSpec('sim', 'ctamd_sim', 'sim', parameters={'wait_for_subscribers': 2} if bag_path else {}),
            NodeSpec('driver', 'ctamd_driver', 'driver', parameters={'wait_for_subscribers': 2} if bag_path else {}),
        ]
    if profile:
        # The profile player exits when the profile ends: that ends the run.
        nodes.append(NodeSpec('speed_profile', 'ctamd_bringup', 'speed_profile', required=True,
                              parameters={'profile': profile}))
    return nodes


def stop_order(nodes: list[NodeSpec]) -> list[NodeSpec]:
    """The lock-step source (the sim, or the composed engine) first, so nothing new is sent
    while the others stop; the recorder last, so the bag gets everything sent."""
    rank = {'sim': 0, 'composed': 0, 'recorder': 2}
    return sorted(reversed(nodes), key=lambda n: rank.get(n.name, 1))


def default_params_file() -> Path:
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory('ctamd_bringup')) / 'config' / 'engine.yaml'


def write_run_params(base: str | Path, out: str | Path, *, method: str | None = None,
                     topology: str | None = None, initial_rpm: float | None = None) -> Path:
    """Copy the engine YAML with the run's overrides, return the new path.

    ``initial_rpm``: the crank starts at this speed (the profile's first), so a
    run does not begin with a ramp from the sim's default speed.
    """
    if method is not None and method not in METHODS:
        raise ValueError(f'method must be one of {METHODS}, got {method!r}')
    if topology is not None and topology not in TOPOLOGIES:
        raise ValueError(f'topology must be one of {TOPOLOGIES}, got {topology!r}')
    doc = yaml.safe_load(Path(base).read_text()) or {}
    doc = copy.deepcopy(doc)
    shared = doc.setdefault('/**', {}).setdefault('ros__parameters', {})
    if topology:
        shared.setdefault('model', {}).setdefault('drive', {})['topology'] = topology
    if method:
        drv = doc.setdefault('driver', {}).setdefault('ros__parameters', {})
        drv['plan_method'] = method
        if method == 'baseline':
            # The cubic comes to rest exactly at the contact, so the valve creeps
            # onto it on the weak cogging there: allow 5 ms, not 1 ms, after the
            # plan's end before the supervisor calls it a missed landing.
            drv.setdefault('supervisor', {}).setdefault('landing_timeout_s', 5.0e-3)
    # The planner presolves its own `method`: make it the one the driver will ask for, so a
    # baseline or reference run does not spend its start-up solving the Nelder-Mead grid.
    asked = (doc.get('driver') or {}).get('ros__parameters', {}).get('plan_method')
    if asked:
        doc.setdefault('planner', {}).setdefault('ros__parameters', {})['method'] = asked
    if initial_rpm:
        sim = doc.setdefault('sim', {}).setdefault('ros__parameters', {})
        sim.setdefault('crank', {})['initial_speed_rpm'] = float(initial_rpm)
    # Every node reads the model from this very file.
    shared['model_file'] = str(Path(out).resolve())
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(yaml.dump(doc, Dumper=_NoAliasDumper, sort_keys=False))
    return out


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's parameter-file parser rejects YAML anchors/aliases: never write them."""

    def ignore_aliases(self, data):
        return True
