"""Engine-speed profiles: holds and ramps, from YAML or a command-line string.

A profile is a list of segments played back to back in simulated time:

- ``{hold: RPM, duration: S}``       stay at RPM for S seconds;
- ``{ramp_to: RPM, duration: S}``    go linearly from the previous speed to RPM.

Command-line form: comma-separated ``RPM:S`` (hold) and ``RPM~S`` (ramp), e.g.
``1500:0.2,6000~0.3,6000:0.2``.  The first segment must be a hold (a ramp needs
a speed to start from).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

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
