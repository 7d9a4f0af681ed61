"""The driver's side of the lock-step protocol (no rclpy).

The sim publishes ActuatorState k and waits for ActuatorCommand k; while it
waits it re-publishes state k.  Per incoming state the client decides:

- ``STEP``: a new step (k = last + 1, or a gap, counted): run the control step
  and answer it (``answered(cmd)`` keeps the command for re-sends);
- ``RESEND``: state k again (k = last answered): send the command already
  computed for k, never run the control step twice;
- ``REJECT``: the valve list or an array size does not match: answer 0 V;
- ``IGNORE``: older than the last answered step, more than ``max_step_jump``
  ahead of it (one bogus index must not move the client out of the sim's
  reach), or no valves known yet;
- ``WAIT``: the first state, but fewer than ``wait_for_subscribers`` listen on
  actuator/command (a recorder that must not miss a step): the sim re-sends it.

Resynchronising: ``resync_states`` ignored states in a row whose steps are
consistent (each 0..``max_step_jump`` after the one before: the sim
re-sending the state it waits on) are adopted: the last of them is a STEP.
So a bogus step that was adopted (the first state, or a plausible jump) is
left behind within a few re-sends, and a restarted sim is followed.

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


MAX_STEP_JUMP = 1_000_000      # steps (50 s at 20 kHz): a larger jump is not the sim's
RESYNC_STATES = 3              # consistent ignored states in a row that the client follows


class LockStepClient:
    def __init__(self, valve_names: Sequence[str] = (), wait_for_subscribers: int = 1,
                 max_step_jump: int = MAX_STEP_JUMP, resync_states: int = RESYNC_STATES):
        self.valve_names: list[str] | None = list(valve_names) or None
        self.wait_for_subscribers = int(wait_for_subscribers)
        self.max_step_jump, self.resync_states = int(max_step_jump), int(resync_states)
        self.last_step: int | None = None
        self.last_command = None
        self._ignored: list[int] = []      # the consistent run of ignored steps so far
        self.stats = dict(commands_published=0, states=0, rejected_states=0, step_gaps=0, duplicate_states=0,
                          old_states=0, commands=0, implausible_steps=0, resyncs=0)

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
        step = int(step)
        last = self.last_step
        if last is not None and step == last and self.last_command is not None:
            st['duplicate_states'] += 1
            self._ignored.clear()
            return Action.RESEND
        if last is not None and not 0 < step - last <= self.max_step_jump:
            st['old_states' if step <= last else 'implausible_steps'] += 1
            if not self._follow(step):
                return Action.IGNORE
            st['resyncs'] += 1
        elif last is not None and step != last + 1:
            st['step_gaps'] += 1
        self._ignored.clear()
        self.last_step = step
        return Action.STEP

    def _follow(self, step: int) -> bool:
        """Add an ignored step to the consistent run (or start a new one); True: resynchronise to it."""
        run = self._ignored
        if run and not 0 <= step - run[-1] <= self.max_step_jump:
            run.clear()
        run.append(step)
        return len(run) >= self.resync_states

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
