"""Engine-speed profiles: holds and ramps, from YAML or a command-line string.

A profile is a list of segments played back to back in simulated time:

- ``{hold: RPM, duration: S}``       stay at RPM for S seconds;
- ``{ramp_to: RPM, duration: S}``    go linearly from the previous speed to RPM.

Command-line form: comma-separated ``RPM:S`` (hold) and ``RPM~S`` (ramp), e.g.
``1500:0.2,6000~0.3,6000:0.2``.  The first segment must be a hold (a ramp needs
a speed to start from).

A drive-cycle trace is a :class:`SpeedTrace`: a CSV file of time and speed
rows, played with linear interpolation between them (:func:`load_speed`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ctamd_runtime.speed import speed_command_error

MAX_RPM = 20000.0


class ProfileError(ValueError):
    pass


@dataclass(frozen=True)
class Segment:
    kind: str       # 'hold' or 'ramp'
    rpm: float      # target speed
    duration: float  # s


class SpeedProfile:
    def __init__(self, segments):
        segs = list(segments)
        if not segs:
            raise ProfileError('a speed profile needs at least one segment')
        if segs[0].kind != 'hold':
            raise ProfileError('the first segment must be a hold (a ramp needs a start speed)')
        for i, s in enumerate(segs):
            if s.kind not in ('hold', 'ramp'):
                raise ProfileError(f'segment {i}: kind must be hold or ramp, got {s.kind!r}')
            if not (np.isfinite(s.rpm) and 0 < s.rpm <= MAX_RPM):
                raise ProfileError(f'segment {i}: speed must be in (0, {MAX_RPM:.0f}] rpm, got {s.rpm}')
            if not (np.isfinite(s.duration) and s.duration > 0):
                raise ProfileError(f'segment {i}: duration must be > 0 s, got {s.duration}')
        self.segments = tuple(segs)
        # Breakpoints of a piecewise-linear speed(t); a hold after a different
        # speed is a step (two points at the same instant).
        t, v, now = [0.0], [segs[0].rpm], 0.0
        for s in segs:
            if s.kind == 'hold':
                t.append(now)
                v.append(s.rpm)
            now += s.duration
            t.append(now)
            v.append(s.rpm)
        self._t = np.array(t)
        self._v = np.array(v)

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.segments))

    def speed(self, t):
        """Commanded speed at time t (s since the profile started), rpm."""
        return np.interp(t, self._t, self._v)

    def speeds(self):
        """The distinct speeds held, in order (for per-speed summaries)."""
        return [s.rpm for s in self.segments if s.kind == 'hold']

    @classmethod
    def parse(cls, text: str) -> 'SpeedProfile':
        segs = []
        for item in filter(None, (x.strip() for x in text.split(','))):
            sep = ':' if ':' in item else '~' if '~' in item else None
            if sep is None:
                raise ProfileError(f'profile item {item!r}: expected RPM:SECONDS or RPM~SECONDS')
            rpm, dur = item.split(sep, 1)
            try:
                segs.append(Segment('hold' if sep == ':' else 'ramp', float(rpm), float(dur)))
            except ValueError:
                raise ProfileError(f'profile item {item!r}: numbers expected') from None
        return cls(segs)

    @classmethod
    def from_list(cls, items) -> 'SpeedProfile':
        segs = []
        for i, d in enumerate(items or []):
            if not isinstance(d, dict) or 'duration' not in d or len(set(d) & {'hold', 'ramp_to'}) != 1:
                raise ProfileError(f'segment {i}: expected {{hold: RPM, duration: S}} or {{ramp_to: RPM, duration: S}}')
            kind = 'hold' if 'hold' in d else 'ramp'
            try:
                segs.append(Segment(kind, float(d.get('hold', d.get('ramp_to'))), float(d['duration'])))
            except (TypeError, ValueError):
                raise ProfileError(f'segment {i}: numbers expected, got {d}') from None
        return cls(segs)

    @classmethod
    def from_yaml(cls, path) -> 'SpeedProfile':
        try:
            doc = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as e:
            raise ProfileError(f'cannot read speed profile {path}: {e}') from e
        if not isinstance(doc, dict) or 'segments' not in doc:
            raise ProfileError(f'{path}: expected a mapping with a "segments" list')
        return cls.from_list(doc['segments'])

    @classmethod
    def load(cls, spec: str) -> 'SpeedProfile':
        """A YAML file path or a command-line profile string."""
        if spec.endswith(('.yaml', '.yml')):
            return cls.from_yaml(spec)
        return cls.parse(spec)

    def __str__(self):
        return ','.join(f"{s.rpm:g}{':' if s.kind == 'hold' else '~'}{s.duration:g}" for s in self.segments)


TRACE_HEADER = ('time_s', 'speed_rpm')


class SpeedTrace:
    """Engine speed against time from a CSV file; linear between rows, the last speed held after.

    The file: a header line ``time_s,speed_rpm``, then one row per line, time in
    simulated seconds from 0 and strictly increasing, speed in rpm by the suite's
    rule for a speed command (:func:`ctamd_runtime.speed.speed_command_error`).
    Blank lines and lines starting with ``#`` are skipped.  Every error names its
    line.  A step is two rows a short time apart (the sim's crank rate limit
    smooths it anyway).
    """

    def __init__(self, t, rpm, name: str = 'trace'):
        self._t = np.asarray(t, dtype=float)
        self._v = np.asarray(rpm, dtype=float)
        self.name = name

    @classmethod
    def from_csv(cls, path) -> 'SpeedTrace':
        path = Path(path)
        try:
            lines = path.read_text().splitlines()
        except (OSError, UnicodeDecodeError) as e:
            raise ProfileError(f'cannot read speed trace {path}: {e}') from e
        return cls.parse(lines, str(path))

    @classmethod
    def parse(cls, lines, name: str = 'trace') -> 'SpeedTrace':
        t, v, header = [], [], None
        for no, line in enumerate(lines, 1):
            text = line.strip()
            if not text or text.startswith('#'):
                continue
            cells = [c.strip() for c in text.split(',')]
            where = f'{name} line {no}'
            if header is None:
                header = tuple(c.lower() for c in cells)
                if header != TRACE_HEADER:
                    raise ProfileError(f'{where}: expected the header "{",".join(TRACE_HEADER)}", got {text!r}')
                continue
            if len(cells) != 2:
                raise ProfileError(f'{where}: expected 2 columns (time_s,speed_rpm), got {len(cells)}: {text!r}')
            try:
                ts, rpm = float(cells[0]), float(cells[1])
            except ValueError:
                raise ProfileError(f'{where}: numbers expected, got {text!r}') from None
            if not np.isfinite(ts):
                raise ProfileError(f'{where}: time {cells[0]!r} is not a finite number')
            if not t and ts != 0.0:
                raise ProfileError(f'{where}: the trace must start at time 0 s, got {ts:g} s')
            if t and ts <= t[-1]:
                raise ProfileError(f'{where}: time {ts:g} s is not after the previous row\'s {t[-1]:g} s '
                                   '(times must increase strictly)')
            err = speed_command_error(rpm)
            if err:
                raise ProfileError(f'{where}: {err}')
            t.append(ts)
            v.append(rpm)
        if header is None:
            raise ProfileError(f'{name}: empty trace (expected the header "{",".join(TRACE_HEADER)}" and rows)')
        if len(t) < 2:
            raise ProfileError(f'{name}: a trace needs at least two rows (it has {len(t)})')
        return cls(t, v, name)

    @property
    def duration(self) -> float:
        return float(self._t[-1])

    @property
    def times(self) -> np.ndarray:
        return self._t.copy()

    @property
    def rpm(self) -> np.ndarray:
        return self._v.copy()

    def speed(self, t):
        """Commanded speed at time t (s since the trace started), rpm."""
        return np.interp(t, self._t, self._v)

    def __str__(self):
        return (f'trace {self.name} ({len(self._t)} rows, {self._v.min():.0f}..{self._v.max():.0f} rpm)')


def load_speed(profile: str = '', trace_file: str = ''):
    """The speed source of a run: the trace file if one is given, else the profile."""
    if trace_file:
        return SpeedTrace.from_csv(trace_file)
    return SpeedProfile.load(profile)


class TimeJump(ValueError):
    """The clock moved backwards, or forward far beyond one timer period."""


JUMP_PERIODS = 100     # a tick this many timer periods after the last one is a jump, not a step
MIN_JUMP_S = 0.1       # ... and at least this much simulated time


class Playback:
    """Profile time from the clock's ticks: it starts at the first tick and refuses time jumps.

    One foreign /clock message at t = 1e6 s used to end the profile (and the
    main job then reported a truncated run as a success).  A tick more than
    ``max(JUMP_PERIODS * period_s, MIN_JUMP_S)`` after the last accepted one,
    or before it, raises :class:`TimeJump` and leaves the playback where it
    was: it goes on with the next tick that follows the accepted ones (after a
    backward jump, once the clock has caught up again).
    """

    def __init__(self, profile: SpeedProfile | SpeedTrace, hold_after_s: float, period_s: float):
        self.profile = profile
        self.end = profile.duration + hold_after_s
        self.max_step_s = max(JUMP_PERIODS * period_s, MIN_JUMP_S)
        self.t0: float | None = None        # clock time of the first tick, s
        self.last: float | None = None      # clock time of the last accepted tick, s
        self.t = 0.0                         # profile time of the last accepted tick, s
        self.jumps = 0

    def advance(self, now_s: float) -> float:
        """The profile time at clock time ``now_s`` (s); TimeJump (nothing changes) if it jumps."""
        if self.t0 is None:
            self.t0 = self.last = now_s
            return 0.0
        dt = now_s - self.last
        if dt < 0.0 or dt > self.max_step_s:
            self.jumps += 1
            raise TimeJump(f'/clock jumped {"back" if dt < 0 else "forward"} by {abs(dt):.6g} s (from '
                           f'{self.last:.6f} s to {now_s:.6f} s; a step is at most {self.max_step_s:g} s): '
                           f'ignored, the profile holds at t={self.t:.3f} s (jump {self.jumps}; is another '
                           '/clock publisher running?)')
        self.last = now_s
        self.t = now_s - self.t0
        return self.t

    @property
    def finished(self) -> bool:
        return self.t0 is not None and self.t >= self.end
