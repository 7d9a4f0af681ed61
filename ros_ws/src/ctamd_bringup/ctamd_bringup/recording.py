"""The recorder's core (no rclpy): which type each topic is recorded as, and the publishers that disagree.

A topic's type is not taken from whoever publishes first: a ``std_msgs/String``
publisher on /diagnostics started before the recorder once made the bag record
String, and every real DiagnosticArray was lost.  The suite's topics are
recorded with the types the suite defines (:data:`TOPIC_TYPES`); a topic outside
the table keeps the type of its first publisher.  A publisher of any other type
is not recorded (DDS matches by type) and :class:`TypeGuard` reports it once.

A long run records its full-rate topics only in windows (:class:`WindowedTopics`):
around every Nth valve event and in windows the user sets, decimated elsewhere.
"""
from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass
from typing import Iterable

# The suite's topics and their types, by name without the leading '/' (relative names resolve in
# the recorder's namespace; /diagnostics and /clock are absolute).
TOPIC_TYPES = {
    'actuator/state': 'ctamd_interfaces/msg/ActuatorState',
    'actuator/command': 'ctamd_interfaces/msg/ActuatorCommand',
    'engine/state': 'ctamd_interfaces/msg/EngineState',
    'engine/command': 'ctamd_interfaces/msg/EngineCommand',
    'valve_events': 'ctamd_interfaces/msg/ValveEvent',
    'controller_state': 'ctamd_interfaces/msg/ControllerState',
    'planned_trajectory': 'ctamd_interfaces/msg/ValveTrajectory',
    'joint_states': 'sensor_msgs/msg/JointState',
    'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    'clock': 'rosgraph_msgs/msg/Clock',
}

# The suite's reliable topics: subscribed at start, before any node publishes, so a run's first
# steps are in the bag.  The others wait for a publisher of their type, whose QoS they adopt.
SUBSCRIBED_AT_START = frozenset(('actuator/state', 'actuator/command', 'engine/state', 'engine/command',
                                 'valve_events', 'controller_state', 'planned_trajectory'))

# The suite's topics sent at (or near) the control rate, and the plans (a drive cycle replans all
# the time, 20 kB each: one a second outside the windows): what a windowed recording thins out.
WINDOWED_TOPICS = ('actuator/state', 'actuator/command', 'controller_state', 'joint_states', 'engine/state',
                   'planned_trajectory@1.0')


def suite_type(name: str) -> str | None:
    """The suite's type for topic ``name`` ('/diagnostics' or 'actuator/state'), None outside the suite."""
    return TOPIC_TYPES.get(name.lstrip('/'))


class TypeGuard:
    """Publishers whose type differs from the one a topic is recorded as: each reported once, counted."""

    def __init__(self):
        self.mismatched: dict[tuple[str, str, str], str] = {}     # (topic, node, type) -> the recorded type

    def check(self, topic: str, recorded: str, publishers: Iterable[tuple[str, str]]) -> list[str]:
        """``publishers``: (node, type) pairs on ``topic``; returns a warning per new mismatch."""
        out = []
        for node, type_name in publishers:
            key = (topic, node, type_name)
            if type_name != recorded and key not in self.mismatched:
                self.mismatched[key] = recorded
                out.append(f'{topic}: publisher {node} sends {type_name}, not {recorded}: '
                           'its messages are not recorded')
        return out

    @property
    def count(self) -> int:
        return len(self.mismatched)

    def report(self) -> str:
        """The final report's line: the count, then each one."""
        items = ''.join(f'\n  {t}: {n} [{ty}, recorded {rec}]' for (t, n, ty), rec in sorted(self.mismatched.items()))
        return f'mismatched publishers: {self.count}{items}'


# -- full-rate windows -------------------------------------------------------------------------------

def parse_window_topics(items) -> tuple[list[str], dict[str, float]]:
    """['actuator/state', 'planned_trajectory@1.0'] → the names, and each 'name@S' name's own decimation period (s)."""
    names, periods = [], {}
    for item in items:
        name, at, period = str(item).partition('@')
        name = name.strip()
        if not name:
            continue
        names.append(name)
        if at:
            try:
                periods[name] = float(period)
            except ValueError:
                raise ValueError(f'window topic {item!r}: expected NAME or NAME@SECONDS') from None
            if not periods[name] >= 0:
                raise ValueError(f'window topic {item!r}: the period must be >= 0 s')
    return names, periods


def parse_windows(text: str) -> list[tuple[float, float]]:
    """'10-10.5,300-301' → [(10.0, 10.5), (300.0, 301.0)] (simulated s); ValueError says which item is wrong."""
    out = []
    for item in filter(None, (x.strip() for x in (text or '').split(','))):
        try:
            a, b = (float(x) for x in item.split('-'))
        except ValueError:
            raise ValueError(f'window {item!r}: expected START-END in simulated seconds, e.g. 10-10.5') from None
        if not (0.0 <= a < b) or b == float('inf'):
            raise ValueError(f'window {item!r}: need 0 <= START < END (finite)')
        out.append((a, b))
    return out


class Intervals:
    """Disjoint, sorted [start, end] intervals (ns); adding one merges the overlapping ones."""

    def __init__(self):
        self.starts: list[int] = []
        self.ends: list[int] = []

    def add(self, t0: int, t1: int):
        i = bisect.bisect_left(self.ends, t0)            # first interval that ends at or after t0
        j = bisect.bisect_right(self.starts, t1)         # intervals i..j-1 overlap [t0, t1]
        if i < j:
            t0, t1 = min(t0, self.starts[i]), max(t1, self.ends[j - 1])
        self.starts[i:j] = [t0]
        self.ends[i:j] = [t1]

    def __contains__(self, t: int) -> bool:
        i = bisect.bisect_right(self.starts, t) - 1
        return i >= 0 and t <= self.ends[i]

    def __len__(self):
        return len(self.starts)

    def total(self) -> int:
        return sum(b - a for a, b in zip(self.starts, self.ends))


@dataclass(frozen=True)
class WindowConfig:
    """Which messages of the full-rate topics a windowed recording keeps.

    A message of a windowed topic is kept if its time lies in a window, else at
    most one per ``decimate_period_s`` of simulated time per topic (0 = none
    outside the windows); a topic in ``periods`` is only decimated, at its own
    period, windows or not (the plans: 20 kB each, and not needed at full rate).  Windows: every ``every_n_events``-th valve event
    (from ``pre_s`` before the valve left its contact to ``post_s`` after it
    landed) and the user's ``fixed`` windows.  The events come after their
    transitions, so the messages wait ``delay_s`` (simulated) before the
    decision; a window reaching further back is cut (counted as truncated).
    """
    topics: frozenset
    every_n_events: int = 500
    pre_s: float = 5e-3
    post_s: float = 5e-3
    fixed: tuple = ()
    decimate_period_s: float = 0.01
    delay_s: float = 0.1
    periods: tuple = ()          # (topic, decimation period s) pairs: a topic's own period

    def __post_init__(self):
        if self.every_n_events < 0 or min(self.pre_s, self.post_s, self.decimate_period_s) < 0:
            raise ValueError('window counts and times must be >= 0')
        if self.delay_s <= 0:
            raise ValueError('window_delay_s must be > 0')


@dataclass
class WindowStats:
    events: int = 0
    windows: int = 0           # event windows opened
    truncated: int = 0         # ... whose start had already been decided for some topic
    in_window: int = 0         # messages kept because they fell in a window
    decimated: int = 0         # ... kept by the decimation
    dropped: int = 0

    def report(self, intervals: Intervals) -> str:
        return (f'full-rate windows: {self.windows} from {self.events} valve events ({self.truncated} truncated), '
                f'{len(intervals)} merged covering {intervals.total() * 1e-9:.3f} s simulated; windowed topics: '
                f'{self.in_window} messages in windows, {self.decimated} decimated, {self.dropped} dropped')


class WindowedTopics:
    """The recorder's window logic (no rclpy): offer messages, tell it events, write what it releases."""

    def __init__(self, cfg: WindowConfig):
        self.cfg = cfg
        self.windows = Intervals()
        for a, b in cfg.fixed:
            self.windows.add(round(a * 1e9), round(b * 1e9))
        self.buffers: dict[str, deque] = {}
        self.horizon: dict[str, int] = {}       # per topic: messages up to this time are decided
        self.next_keep: dict[str, int] = {}     # per topic: the decimation's next slot start (ns)
        self.stats = WindowStats()
        self._delay = int(cfg.delay_s * 1e9)
        self._period = round(cfg.decimate_period_s * 1e9)
        self._periods = {t: round(s * 1e9) for t, s in cfg.periods}

    def windowed(self, topic: str) -> bool:
        return topic in self.cfg.topics

    def event(self, start_s: float, end_s: float) -> bool:
        """A valve event (left its contact at start_s, landed at end_s); True if it opened a window."""
        self.stats.events += 1
        n = self.cfg.every_n_events
        if not n or (self.stats.events - 1) % n:
            return False
        t0, t1 = round((start_s - self.cfg.pre_s) * 1e9), round((end_s + self.cfg.post_s) * 1e9)
        if any(h >= t0 for h in self.horizon.values()):
            self.stats.truncated += 1
        self.windows.add(t0, t1)
        self.stats.windows += 1
        return True

    def offer(self, topic: str, t_ns: int, data, bag_ns: int | None = None) -> list:
        """A message of a windowed topic, stamped t_ns (its header: what the windows are decided on);
        returns the (topic, bag time, data) now decided to be kept (bag time: ``bag_ns``, else t_ns)."""
        buf = self.buffers.setdefault(topic, deque())
        buf.append((t_ns, t_ns if bag_ns is None else bag_ns, data))
        return self._release(topic, t_ns - self._delay)

    def flush(self) -> list:
        """At the end: decide every waiting message with the windows known."""
        out = []
        for topic in list(self.buffers):
            out += self._release(topic, None)
        return out

    def _release(self, topic, until) -> list:
        buf, out = self.buffers[topic], []
        period = self._periods.get(topic, self._period)
        windowed = topic not in self._periods          # a topic with its own period: decimated only
        while buf and (until is None or buf[0][0] <= until):
            t, bag_t, data = buf.popleft()
            self.horizon[topic] = t
            if windowed and t in self.windows:
                self.stats.in_window += 1
                out.append((topic, bag_t, data))
            elif period and t >= self.next_keep.get(topic, 0):
                self.next_keep[topic] = (t // period + 1) * period
                self.stats.decimated += 1
                out.append((topic, bag_t, data))
            else:
                self.stats.dropped += 1
        return out
