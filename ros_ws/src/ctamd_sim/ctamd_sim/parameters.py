"""Every parameter of the sim node: the suite-wide keys, the node's wiring and the EngineSim config.

Two are live (the node applies a new value at once): the publishing
decimations ``joint_states_every`` and ``engine_state_every``.  Everything
else shapes the loop, its timers or the simulated engine when the node starts,
so it is read-only: restart the node to change it.
"""
from __future__ import annotations

from ctamd_runtime.schema import SHARED, Param, Schema
from ctamd_runtime.speed import MAX_SPEED_RPM

from . import clock, config

NODE = (
    Param('mode', 'lock_step', 'lock_step (wait for each command) | free_run (wall timer, hold last command)',
          choices=('lock_step', 'free_run')),
    Param('watchdog_timeout', 1.0, 'wall time without a command before the sim holds 0 V and flags '
          'watchdog_tripped', unit='s', lo=1e-3, hi=3600.0),
    Param('watchdog_step_period', 0.1, 'wall time per step while the watchdog holds (lock_step)', unit='s',
          lo=1e-3, hi=60.0),
    Param('republish_period', 0.25, 'wall time between re-publications of the state a command is awaited for',
          unit='s', lo=1e-3, hi=60.0),
    Param('free_run_real_time_factor', 0.05, 'free_run: simulated s per wall s', lo=1e-6, hi=100.0),
    Param('free_run_tick', 0.01, 'free_run: wall timer period', unit='s', lo=1e-4, hi=10.0),
    Param('joint_states_every', 10, 'publish joint_states every N steps (0 = never)', lo=0, hi=10 ** 9, live=True),
    Param('engine_state_every', 1, 'publish engine/state every N steps (0 = never)', lo=0, hi=10 ** 9, live=True),
    Param('diagnostics_period', 1.0, 'wall time between /diagnostics messages', unit='s', lo=1e-2, hi=3600.0),
    Param('wait_for_subscribers', 1, 'lock_step: publish the first state only once actuator/state has this many '
          'subscribers (the driver, plus a recorder that must not miss a step)', lo=0, hi=64),
    Param('max_speed_rpm', MAX_SPEED_RPM, 'engine/command speeds above are rejected (the driver\'s rule)',
          unit='rpm', lo=1.0, hi=1e6),
    Param('parameter_services', True, 'offer the ROS parameter services (ros2 param); false takes 6 services out '
          "of the executor's wait set, for speed (read from the command line / params file before the node "
          'exists)'),
)

SCHEMA = Schema('sim', (SHARED, *NODE, clock.SCHEMA, config.SCHEMA))

# node attribute each live parameter sets
LIVE_ATTRIBUTES = {'joint_states_every': 'js_every', 'engine_state_every': 'es_every'}
assert set(LIVE_ATTRIBUTES) == set(SCHEMA.live)
