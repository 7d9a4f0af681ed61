"""The composed engine's parameters: composed of the driver's and the sim's schemas.

Their own parameters under ``driver.`` and ``sim.`` (:func:`section`), the suite-wide
ones once, unprefixed, less the lock-step transport's (no topic joins driver and
plant), plus the composed node's own.  It takes the engine YAML's ``driver:`` and
``sim:`` sections as they are (:func:`from_params_files`), so one engine YAML serves
both ways of running.  All are read once at start-up but the sim's two publishing
decimations (live, as in the sim node).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from ctamd_driver.parameters import SCHEMA as DRIVER
from ctamd_runtime.schema import SHARED, Param, Schema, params_file_section
from ctamd_sim.parameters import SCHEMA as SIM


def section(schema: Schema, prefix: str, leave_out=()) -> Schema:
    """``schema``'s own parameters under ``<prefix>.`` (the suite-wide ones stay unprefixed, once, in
    the composing schema), without ``leave_out``; its cross-field checks run on :func:`sub_config`."""
    params = tuple(dataclasses.replace(p, name=f'{prefix}.{p.name}') for p in schema
                   if p.name not in SHARED and p.name not in leave_out)
    return Schema(prefix, params, check=lambda cfg: sub_config(cfg, schema, prefix) and None)


def sub_config(cfg: dict, schema: Schema, prefix: str) -> dict:
    """The resolved flat config of ``schema`` that a composed config ``cfg`` stands for (what the
    separate node would have declared; a parameter left out keeps its default)."""
    return schema.resolve({p.name: cfg[p.name if p.name in SHARED else f'{prefix}.{p.name}'] for p in schema
                           if (p.name if p.name in SHARED else f'{prefix}.{p.name}') in cfg})


# the lock-step transport's: the composed loop has no topic between the driver and the plant
DRIVER_LEFT_OUT = ('valve_names', 'wait_for_subscribers', 'stale_check_period')
SIM_LEFT_OUT = ('mode', 'watchdog_timeout', 'watchdog_step_period', 'republish_period', 'free_run_real_time_factor',
                'free_run_tick', 'wait_for_subscribers', 'parameter_services', 'diagnostics_period')
SECTIONS = (('driver', DRIVER, DRIVER_LEFT_OUT), ('sim', SIM, SIM_LEFT_OUT))

COMPOSED = Schema('composed', (
    SHARED,              # it publishes /clock itself: use_sim_time is ignored
    Param('wait_for_subscribers', 0, 'start the loop only once each reliable output (engine/state, valve_events, '
          'the actuator topics, controller_state) has this many subscribers (a recorder that must not miss a '
          'step)', lo=0, hi=64),
    Param('planner_wait_s', 10.0, 'at start, wall time to wait for the planner service before time runs '
          'without it (on cached plans only)', unit='s', lo=0.0, hi=3600.0),
    Param('hold_for_plans', 'uncovered', 'time stands while a plan request is in flight to an available planner '
          'and a valve kind has no covering plan for the engine speed (uncovered), while any is in flight '
          '(always: the plans a lock-step pair that never outruns the planner has), or never',
          choices=('uncovered', 'always', 'never')),
    Param('slice_steps', 200, 'steps per loop slice; between slices the node takes speed commands, plans and '
          'service calls', unit='steps', lo=1, hi=100000),
    Param('compiled_loop', True, 'run the stretches of steps with nothing to publish in the compiled multi-step '
          'loop (ctamd_bringup.composed_loop; with the default decimations every step publishes, so none)'),
    Param('actuator_every', 1, 'publish actuator/state and actuator/command (the in-memory interface, for the '
          "bag's traces) every N steps (0 = never)", unit='steps', lo=0, hi=10 ** 9),
    *(section(schema, name, out) for name, schema, out in SECTIONS),
))
# composed parameter -> (section, that node's live parameter)
COMPOSED_LIVE = {'sim.joint_states_every': 'joints', 'sim.engine_state_every': 'engine'}
assert set(COMPOSED_LIVE) == set(COMPOSED.live)


def from_params_files(paths) -> dict:
    """The ``driver:`` and ``sim:`` sections (over ``/**``) of ROS params files, later files winning,
    as composed parameters (``{'driver.plan_method': 'baseline', ...}``); keys the composed engine
    does not take (the suite-wide ones, which it reads from ``/**`` itself, and the left-out
    ones) are dropped."""
    out = {}
    for path in paths:
        doc = yaml.safe_load(Path(path).read_text()) or {}
        for name, _schema, _ in SECTIONS:
            for k, v in params_file_section(doc, name).items():
                if f'{name}.{k}' in COMPOSED and k not in SHARED:
                    out[f'{name}.{k}'] = v
    return out


def params_files(argv) -> list[str]:
    """The ``--params-file`` paths of a ROS command line (those after ``--ros-args``)."""
    argv = list(argv or [])
    files, ros = [], False
    for i, a in enumerate(argv):
        if a == '--ros-args':
            ros = True
        elif a == '--':
            ros = False
        elif ros and a == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
    return files
