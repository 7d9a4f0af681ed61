"""The sim's side of the lock-step protocol, without rclpy (sim_node.py wires it to ROS).

Mode ``lock_step`` (default; docs/design.md §2.4):

1. the server publishes the state of step k: ``engine/state`` first (so a
   driver that needs the crank angle of step k can pair them by ``step``),
   then ``/clock`` when k is a multiple of ``clock_every`` (the decimated
   clock, :mod:`ctamd_sim.clock`: the driver works from step indices, the
   other nodes need no 50 µs resolution), then ``actuator/state``;
2. it waits for the command whose ``step`` is k;
3. on that command it integrates k → k+1 with the command's voltages held over
   the step and publishes step k+1 — the loop is driven by the command, no
   timer sits in the fast path.

A command for step k−1 is the answer to a state re-published while the first
answer was on its way: a duplicate, ignored and counted.  Any other step
(stale or future), a ``voltage`` length that is not the valve count, or
``valve_names`` neither empty nor equal to the sim's are rejected (throttled
warning, counter).  An empty ``valve_names`` saves the sender 16 strings per
step.  NaN → 0 V, ±inf and over-range voltages are clipped by EngineSim and
counted here.

Until the first accepted command the server re-publishes state 0 every
``republish_period`` s, and only once ``actuator/state`` has
``wait_for_subscribers`` subscribers (a late subscriber, or a lost message,
never blocks the loop); later, while waiting for command k, it re-publishes
state k at the same period.  Watchdog: after the first command, if none
arrives for ``watchdog_timeout`` s, the server sets ``watchdog_tripped``,
holds 0 V and advances one step every ``watchdog_step_period`` s, so a driver
sees time move and the valves fall back to their latch under the cogging; a
valid command for the current step clears it.

Mode ``free_run``: every ``free_run_tick`` s the server advances
``free_run_real_time_factor·tick/dt`` steps holding the last command (any step
index accepted) and publishes the last state of the tick.

Every time is wall time from the ``clock`` callable (``time.monotonic`` in the
node, a fake in tests); ``on_timer`` is called every ``timer_period`` s.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ctamd_runtime.speed import MAX_SPEED_RPM, speed_command_error

from .faults import inject

MODES = ('lock_step', 'free_run')
WARN_THROTTLE_S = 2.0        # one warning per kind per this many seconds
REJECTIONS = ('rejected_stale_step', 'rejected_bad_shape', 'rejected_bad_names')
# the node parameters LockStepServer takes as they are (its keyword arguments)
SERVER_PARAMS = ('mode', 'watchdog_timeout', 'watchdog_step_period', 'republish_period',
                 'free_run_real_time_factor', 'free_run_tick', 'joint_states_every', 'engine_state_every',
                 'wait_for_subscribers', 'max_speed_rpm')


@dataclass(frozen=True)
class Outputs:
    """Where the server sends a state: callables taking the Measurement (and the watchdog flag)."""
    engine: Callable            # engine(m): engine/state
    state: Callable             # state(m, watchdog_tripped): actuator/state
    joints: Callable            # joints(m): joint_states
    clock: Callable | None = None   # clock(step): /clock, every clock_every steps


class _Throttle:
    """Passes a message at most once per ``period`` s (per kind of warning, like rclpy's per call site)."""

    def __init__(self, clock, period=WARN_THROTTLE_S):
        self.clock, self.period, self.last = clock, period, None

    def __call__(self) -> bool:
        now = self.clock()
        if self.last is not None and now - self.last < self.period:
            return False
        self.last = now
        return True


class LockStepServer:
    """Decides, for each command and timer tick, whether the sim steps, re-publishes or rejects."""

    def __init__(self, sim, out: Outputs, *, mode='lock_step', watchdog_timeout=1.0, watchdog_step_period=0.1,
                 republish_period=0.25, free_run_real_time_factor=0.05, free_run_tick=0.01,
                 joint_states_every=10, engine_state_every=1, wait_for_subscribers=1,
                 max_speed_rpm=MAX_SPEED_RPM, clock_every: int = 1, subscriber_count: Callable[[], int] = lambda: 0, clock: Callable[[], float] = time.monotonic,
                 log=None):
        if mode not in MODES:
            raise ValueError(f"mode must be 'lock_step' or 'free_run', got {mode!r}")
        self.sim, self.out, self.mode, self.clock, self.log = sim, out, mode, clock, log
        self.names = list(sim.valve_names)
        self.n = sim.n_valves
        self.watchdog_timeout = watchdog_timeout
        self.max_speed_rpm = max_speed_rpm
        self.watchdog_step_period = watchdog_step_period
        self.republish_period = republish_period
        self.js_every, self.es_every = joint_states_every, engine_state_every
        if int(clock_every) < 1:
            raise ValueError(f'clock_every must be >= 1, got {clock_every!r}')
        self.clock_every = int(clock_every)
        self.wait_subs = wait_for_subscribers if mode == 'lock_step' else 0
        self.subscriber_count = subscriber_count
        if mode == 'lock_step':
            self.timer_period = max(min(republish_period, watchdog_step_period, watchdog_timeout) / 2.0, 1e-3)
        else:
            self.timer_period = free_run_tick
            self.free_steps = max(1, int(round(free_run_real_time_factor * free_run_tick / sim.dt)))
        # counters, in the order of /diagnostics and the final line
        self.counters = dict(states_published=0, commands_accepted=0, duplicate_commands=0,
                             rejected_stale_step=0, rejected_bad_shape=0, rejected_bad_names=0, clamped_voltages=0,
                             rejected_engine_commands=0, watchdog_trips=0, republished=0)
        self.watchdog_tripped = False
        self.first_command = False
        self._zeros = np.zeros(self.n)
        self._hold = self._zeros
        self._last_cmd_wall = clock()
        self._last_pub_wall = 0.0
        self._last_wd_step_wall = 0.0
        self._diag_wall, self._diag_step = clock(), 0
        self._throttle = {k: _Throttle(clock) for k in ('reject', 'clamp', 'engine')}

    # -- publishing ----------------------------------------------------------
    def start(self):
        """Publish the first state (when every expected subscriber is there; else the timer will)."""
        if self.subscribers_ready():
            self._publish(self.sim.measurement)

    def subscribers_ready(self) -> bool:
        return self.first_command or self.subscriber_count() >= self.wait_subs

    def _publish(self, m):
        k = m.step
        out = self.out
        if self.es_every and k % self.es_every == 0:
            out.engine(m)
        if out.clock is not None and k % self.clock_every == 0:
            out.clock(k)
        out.state(m, self.watchdog_tripped)
        self.counters['states_published'] += 1
        if self.js_every and k % self.js_every == 0:
            self.out.joints(m)
        self._last_pub_wall = self.clock()

    def _advance(self, voltage):
        sim, c = self.sim, self.counters
        before = sim.counters['clamped_commands']
        m = sim.step(voltage)         # NaN → 0, ±inf / over-range clipped (and counted) by EngineSim
        nclamp = sim.counters['clamped_commands'] - before
        if nclamp:
            c['clamped_voltages'] += nclamp
            self._warn('clamp', f'clamped {nclamp} NaN/inf/over-range voltage(s) at step {m.step - 1} '
                                f'(clamped_voltages = {c["clamped_voltages"]})')
        self._publish(m)

    def _warn(self, kind, text):
        if self.log is not None and (kind is None or self._throttle[kind]()):
            self.log.warning(text)

    def _info(self, text):
        if self.log is not None:
            self.log.info(text)

    # -- commands ------------------------------------------------------------
    def on_command(self, step: int, voltage: np.ndarray, valve_names=()) -> str:
        """Handle one actuator command; returns what happened: 'stepped' (lock_step), 'held'
        (free_run), 'duplicate' or the counter name of the rejection."""
        if self.mode == 'lock_step':
            k = self.sim.step_index
            if step == k - 1 and k > 0:
                self.counters['duplicate_commands'] += 1
                return 'duplicate'
            if step != k:
                return self._reject('rejected_stale_step', f'step {step}, expected {k}')
        if len(voltage) != self.n:
            return self._reject('rejected_bad_shape', f'{len(voltage)} voltages for {self.n} valves')
        if valve_names and list(valve_names) != self.names:
            return self._reject('rejected_bad_names', 'valve_names differ from actuator/state valve_names')
        self._accepted()
        if self.mode == 'lock_step':
            self._advance(voltage)
            return 'stepped'
        self._hold = voltage
        return 'held'

    def _reject(self, key, text) -> str:
        self.counters[key] += 1
        self._warn('reject', f'rejected actuator/command: {text} ({key} = {self.counters[key]})')
        return key

    def _accepted(self):
        self.counters['commands_accepted'] += 1
        self.first_command = True
        self._last_cmd_wall = self.clock()
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self._info(f'commands are back at step {self.sim.step_index}; watchdog cleared')

    # -- timer ---------------------------------------------------------------
    def on_timer(self):
        """Call every ``timer_period`` s: watchdog and re-publish (lock_step), or one tick (free_run)."""
        now = self.clock()
        if self.mode == 'free_run':
            self._free_run_tick(now)
        elif self._check_watchdog(now):
            if now - self._last_wd_step_wall >= self.watchdog_step_period:
                self._last_wd_step_wall = now
                self._advance(self._zeros)
        elif now - self._last_pub_wall >= self.republish_period and self.subscribers_ready():
            self.counters['republished'] += 1
            self._publish(self.sim.measurement)

    def _check_watchdog(self, now) -> bool:
        if self.first_command and not self.watchdog_tripped and now - self._last_cmd_wall > self.watchdog_timeout:
            self.watchdog_tripped = True
            self.counters['watchdog_trips'] += 1
            self._hold = self._zeros
            self._warn(None, f'no actuator/command for {self.watchdog_timeout:g} s at step '
                             f'{self.sim.step_index}: holding 0 V (watchdog_tripped)')
        return self.watchdog_tripped

    def _free_run_tick(self, now):
        v = self._zeros if self._check_watchdog(now) else self._hold
        sim = self.sim
        before = sim.counters['clamped_commands']
        for _ in range(self.free_steps - 1):
            sim.step(v)
        self.counters['clamped_voltages'] += sim.counters['clamped_commands'] - before
        self._advance(v)

    # -- engine speed, faults, reporting -------------------------------------
    def on_engine_command(self, rpm: float) -> bool:
        why = speed_command_error(rpm, self.max_speed_rpm)
        if why:
            self.counters['rejected_engine_commands'] += 1
            self._warn('engine', f'rejected engine/command: {why}')
            return False
        self.sim.set_speed_command(rpm)
        return True

    def set_fault(self, valve_name: str, code: int) -> tuple[bool, str]:
        """Inject (or with FAULT_NONE clear) a fault on one valve ('' = every valve): (success, message)."""
        ok, message = inject(self.sim, valve_name, code)
        if not ok:
            return ok, message
        self._info(f'set_fault: {message} at step {self.sim.step_index}')
        return True, message

    @property
    def rejected_commands(self) -> int:
        return sum(self.counters[k] for k in REJECTIONS)

    def step_rate(self) -> float:
        """Steps per wall second since the previous call (the /diagnostics window)."""
        now, k = self.clock(), self.sim.step_index
        rate = (k - self._diag_step) / max(now - self._diag_wall, 1e-9)
        self._diag_wall, self._diag_step = now, k
        return rate

    def summary(self) -> str:
        """'step N k=v ...': the final counters line (after '[sim] final: ')."""
        return f'step {self.sim.step_index} ' + ' '.join(f'{k}={v}' for k, v in self.counters.items())
