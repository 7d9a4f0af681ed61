"""The driver's side of the lock-step protocol (no rclpy).

The sim publishes ActuatorState k and waits for ActuatorCommand k; while it
waits it re-publishes state k.  Per incoming state the client decides:

- ``STEP``: a new step (k = last + 1, or a gap, counted): run the control step
  and answer it (``answered(cmd)`` keeps the command for re-sends);
- ``RESEND``: state k again (k = last answered): send the command already
  computed for k, never run the control step twice;
- ``REJECT``: the valve list or an array size does not match: answer 0 V;
- ``IGNORE``: older than the last answered step, or no valves known yet;
- ``WAIT``: the first state, but fewer than ``wait_for_subscribers`` listen on
  actuator/command (a recorder that must not miss a step): the sim re-sends it.

The valves are the configured ones or, when none are configured, those of
the first state that names any.
"""
from __future__ import annotations

import enum
from typing import Callable, Sequence


class Action(enum.Enum):
    STEP = 'step'
    RESEND = 'resend'
    REJECT = 'reject'
    IGNORE = 'ignore'
    WAIT = 'wait'


class LockStepClient:
    def __init__(self, valve_names: Sequence[str] = (), wait_for_subscribers: int = 1):
        self.valve_names: list[str] | None = list(valve_names) or None
        self.wait_for_subscribers = int(wait_for_subscribers)
        self.last_step: int | None = None
        self.last_command = None
        self.stats = dict(commands_published=0, states=0, rejected_states=0, step_gaps=0, duplicate_states=0,
                          old_states=0, commands=0)

    def on_state(self, step: int, valve_names: Sequence[str], sizes: Sequence[int],
                 subscribers: Callable[[], int]) -> Action:
        """What to do with state ``step`` naming ``valve_names``, its per-valve arrays of ``sizes``;
        ``subscribers()`` counts the command's subscribers (asked only before the first answer)."""
        st = self.stats
        st['states'] += 1
        if self.valve_names is None:
            if not valve_names:
                st['rejected_states'] += 1
                return Action.IGNORE
            self.valve_names = list(valve_names)
        n = len(self.valve_names)
        if list(valve_names) != self.valve_names or any(s != n for s in sizes):
            st['rejected_states'] += 1
            return Action.REJECT
        if self.last_step is None and subscribers() < self.wait_for_subscribers:
            return Action.WAIT
        if self.last_step is not None and step <= self.last_step:
            if step == self.last_step and self.last_command is not None:
                st['duplicate_states'] += 1
                return Action.RESEND
            st['old_states'] += 1
            return Action.IGNORE
        if self.last_step is not None and step != self.last_step + 1:
            st['step_gaps'] += 1
        self.last_step = int(step)
        return Action.STEP

    def answered(self, command):
        """``command`` answers the state just decided (STEP or REJECT): kept for re-sends."""
        self.last_command = command
        self.stats['commands'] += 1

    def published(self):
        """A command went out (an answer, a re-send or the stale-state zero command)."""
        self.stats['commands_published'] += 1

    @property
    def stale_step(self) -> int:
        """The step a zero command carries when the states stop (the last one seen)."""
        return int(self.last_step or 0)


class LoopTimer:
    """Answered steps per second and the callback's time, per diagnostics period."""

    def __init__(self, now: float):
        self._t0, self._n, self._max, self._sum = now, 0, 0.0, 0.0

    def add(self, seconds: float):
        self._n += 1
        self._max = max(self._max, seconds)
        self._sum += seconds

    def period(self, now: float) -> dict:
        """The figures since the last call (as /diagnostics shows them); starts a new period."""
        dt = now - self._t0
        out = {'loop_rate_hz': f'{self._n / dt if dt > 0 else 0.0:.1f}', 'max_callback_ms': f'{self._max * 1e3:.3f}',
               'mean_callback_ms': f'{self._sum / max(self._n, 1) * 1e3:.3f}'}
        self._t0, self._n, self._max, self._sum = now, 0, 0.0, 0.0
        return out
