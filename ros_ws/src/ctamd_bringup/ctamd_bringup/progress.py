"""The main job's progress: engine time played and the real-time factor (no rclpy).

The speed-profile node logs ``progress t=… s`` about once a second of wall time
(:mod:`ctamd_bringup.profile_node`); the main job follows its log
(:class:`LogFollower`) and shows a :class:`ProgressBar`: one line redrawn in
place when stdout is a terminal, else a plain line every ``every_s`` of wall time.
The real-time factor is engine time over wall time since the first engine time
seen (start-up excluded), and over the last stretch ("now").
"""
from __future__ import annotations

import re
import sys
import time
from pathlib import Path

PROGRESS = re.compile(r'(?:progress t=|profile finished at t=)([0-9.eE+-]+) s')
WIDTH = 24


class LogFollower:
    """New complete lines of a growing log file, read from where the last call stopped."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.offset = 0

    def new_lines(self) -> list[str]:
        try:
            with open(self.path, 'rb') as f:
                f.seek(self.offset)
                data = f.read()
        except FileNotFoundError:
            return []
        end = data.rfind(b'\n') + 1           # a half-written last line waits for the next call
        self.offset += end
        return data[:end].decode(errors='replace').splitlines()


def progress_time(line: str) -> float | None:
    m = PROGRESS.search(line)
    return float(m.group(1)) if m else None


class ProgressBar:
    def __init__(self, total_s: float, label: str = '', stream=None, tty: bool | None = None,
                 every_s: float = 30.0, clock=time.monotonic):
        self.total = max(float(total_s), 1e-12)
        self.label = label
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty() if tty is None else tty
        self.every = every_s
        self.clock = clock
        self.first: tuple[float, float] | None = None     # (wall, engine) at the first engine time
        self.prev: tuple[float, float] | None = None      # ... at the previous update
        self.rate_now = float('nan')
        self.engine_s = 0.0
        self.last_line = -float('inf')
        self.drawn = False
        self.closed = False

    def update(self, engine_s: float):
        if self.closed:
            return
        now = self.clock()
        if self.first is None:
            self.first = self.prev = (now, engine_s)
        elif now > self.prev[0]:
            self.rate_now = (engine_s - self.prev[1]) / (now - self.prev[0])
            self.prev = (now, engine_s)
        self.engine_s = engine_s
        if self.tty:
            self._draw()
        elif now - self.last_line >= self.every:
            self.last_line = now
            self.stream.write(self.text() + '\n')
            self.stream.flush()

    @property
    def rate(self) -> float:
        """Mean real-time factor: engine s per wall s since the first engine time seen."""
        if self.first is None or self.clock() <= self.first[0]:
            return float('nan')
        return (self.engine_s - self.first[1]) / (self.clock() - self.first[0])

    def text(self) -> str:
        frac = min(max(self.engine_s / self.total, 0.0), 1.0)
        fill = int(round(frac * WIDTH))
        rate = self.rate
        left = (self.total - self.engine_s) / rate if rate and rate > 0 else float('nan')
        eta = f', ETA {_duration(left)}' if left == left else ''
        rates = f'real-time factor {rate:.3g} (now {self.rate_now:.3g})' if rate > 0 else 'real-time factor -'
        return (f'[engine] {self.label}|{"#" * fill}{"." * (WIDTH - fill)}| {self.engine_s:.2f}/{self.total:.2f} s '
                f'engine ({100 * frac:3.0f} %), {rates}{eta}')

    def echo(self, line: str):
        """Print a line above the bar (a terminal's bar is redrawn under it)."""
        if self.tty and self.drawn:
            self.stream.write('\r\033[K')
        self.stream.write(line + '\n')
        if self.tty and self.drawn:
            self._draw()
        self.stream.flush()

    def close(self):
        """End the bar's line (once); returns the summary text."""
        text = self.text()
        if self.closed:
            return text
        self.closed = True
        if self.tty and self.drawn:
            self.stream.write('\n')
        elif not self.tty and self.first is not None:
            self.stream.write(text + '\n')
        self.stream.flush()
        self.drawn = False
        return text

    def _draw(self):
        self.stream.write('\r\033[K' + self.text())
        self.stream.flush()
        self.drawn = True


def _duration(s: float) -> str:
    if s < 90:
        return f'{s:.0f} s'
    if s < 5400:
        return f'{s / 60:.0f} min'
    return f'{s / 3600:.1f} h'
