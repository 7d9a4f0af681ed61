"""Repeated log lines, throttled per kind with a summary (no rclpy).

A line that repeats every engine cycle (a skipped opening per valve, an event
outside the limits) would flood the log.  Per *kind*: the first line of a
window is logged in full, the rest of the window are counted, and when the
window has passed one summary line says how many there were and for what.
Time is the caller's (the driver's time), so the output is deterministic.
"""
from __future__ import annotations

from dataclasses import dataclass, field

SHOWN = 4                                     # subjects named in a summary


@dataclass
class _Window:
    start: float
    last: float = 0.0                         # time of the last line noted
    count: int = 0                            # lines suppressed in this window
    subjects: dict = field(default_factory=dict)   # subject -> lines suppressed (first seen first)


class LogThrottle:
    """``note(kind, t, line, subject)`` → the lines to log now; ``flush(t)`` → due summaries."""

    def __init__(self, window_s: float = 2.0):
        if not window_s > 0:
            raise ValueError(f'window_s must be > 0, got {window_s!r}')
        self.window_s = float(window_s)
        self._open: dict[str, _Window] = {}
        self.next_due = float('inf')          # the earliest time a summary is due
        self.suppressed = 0                   # total lines not logged in full

    def note(self, kind: str, t: float, line: str, subject: str = '') -> list[str]:
        out = self.flush(t)
        w = self._open.get(kind)
        if w is None:
            self._open[kind] = _Window(t, t)
            self.next_due = min(self.next_due, t + self.window_s)
            out.append(line)
        else:
            w.count, w.last = w.count + 1, t
            if subject:
                w.subjects[subject] = w.subjects.get(subject, 0) + 1
            self.suppressed += 1
        return out

    def flush(self, t: float, force: bool = False) -> list[str]:
        """Summaries of the windows that have passed by ``t`` (all of them when ``force``)."""
        if not force and t < self.next_due:
            return []
        out = []
        for kind, w in list(self._open.items()):
            expired = t >= w.start + self.window_s
            if force or expired:
                del self._open[kind]
                if w.count:
                    out.append(self._summary(kind, w, self.window_s if expired else w.last - w.start))
        self.next_due = min((w.start + self.window_s for w in self._open.values()), default=float('inf'))
        return out

    @staticmethod
    def _summary(kind: str, w: _Window, span: float) -> str:
        subj = list(w.subjects)
        who = ', '.join(subj[:SHOWN]) + (f' and {len(subj) - SHOWN} more' if len(subj) > SHOWN else '')
        return (f'{kind}: {w.count} more in the last {span:.3g} s'
                + (f' on {len(subj)} {"valve" if len(subj) == 1 else "valves"} ({who})' if subj else ''))
