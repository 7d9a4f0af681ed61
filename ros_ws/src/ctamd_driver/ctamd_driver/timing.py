"""Valve timing and the crank-angle event scheduler (no rclpy).

What a commanded angle means
----------------------------
``open_deg`` of a valve is the crank angle at which its lift, while opening,
rises through ``open_ref_fraction`` × full lift (default 0.5: the valve is
half open at the commanded angle).  ``close_deg`` is the crank angle at which
the lift, while closing, falls through ``close_ref_fraction`` × full lift
(default 0.5).  A mid-stroke reference makes the commanded angle independent of
how the plan spends its two free 5 % tails, and it is the instant the valve's
flow area changes fastest.

Angles are given in the valve's *own cylinder* cycle (0 = that cylinder's
firing TDC, 0..720) and shifted by the cylinder's phase from the firing order:
with the default order 1-3-4-2 the cylinders fire at 0/180/360/540 crank deg
(cylinder 1 at 0, 3 at 180, 4 at 360, 2 at 540), so absolute angle =
cylinder angle + offset (mod 720).

Defaults: exhaust open 120° / close 400°, intake open 330° / close 610° — a
4-stroke's timing (exhaust opening before BDC, overlap round the gas-exchange
TDC at 360°) with 280° between a valve's half-lift points.  Why not the
textbook 130/370 and 350/590 (240°): the model allows a whole transition to
take 240 crank deg (ctamd_model ValveLimits.max_total_crank_deg; 6.67 ms at
6000 rpm), and the plans use nearly all of it, so from half-open to landed
plus from leaving the stop to half-closed is ≈ 240° + the landing's bounce.
With 240° between the half-lift points the closing could only start late
(≈ 14° at 6000 rpm with the present plans); 280° leaves a dwell at full lift.
DriverCore warns when a plan pair does not fit the timing.

Scheduling
----------
The transition of a valve starts at time ``t_event − lead`` where ``lead`` is
the plan's time from leaving the contact to the reference lift.  In crank
terms the start angle is ``event − lead·6·rpm`` (crank deg/s = 6·rpm), using
the engine speed at the time of the check.  The scheduler works on the
*unwrapped* crank angle (accumulated over cycles, so the 720° wrap-around
needs no special case) and starts a transition at the control step nearest to
its start time (error ≤ half a step, 0.9 crank deg at 6000 rpm and 20 kHz).

Per valve it keeps the next pending event (alternating open, close) and:

- an **opening** starts only while the valve is latched closed and a plan is
  available; if it cannot start within ``max_late_deg`` crank deg of its start
  angle it is *missed* (skipped, counted; the valve stays closed — the safe
  state) and the next cycle's opening becomes pending;
- a **closing** starts only while the valve is latched open; if it is late
  (e.g. the opening has not latched yet) it starts as soon as the valve
  latches, because a valve left open is the unsafe state; the lateness is
  reported.

The first pending opening after (re)synchronisation lies at least
``start_guard_deg`` ahead, so no transition starts partially.
"""
from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field

import numpy as np

from .parameters import check_fields, default

CYCLE_DEG = 720.0
KINDS = ('intake', 'exhaust')
DIRECTIONS = ('open', 'close')

_NAME_RE = re.compile(r'^cyl(?P<cyl>\d+)_(?P<kind>intake|exhaust)(?:_.*)?$')


class TimingError(ValueError):
    """Bad valve timing parameter or valve name."""


def parse_valve_name(name: str) -> tuple[int, str]:
    """'cyl3_exhaust_b' -> (3, 'exhaust')."""
    m = _NAME_RE.match(name)
    if not m:
        raise TimingError(f"valve name {name!r} is not of the form cyl<N>_<intake|exhaust>[_suffix]")
    return int(m['cyl']), m['kind']


def cylinder_offsets(firing_order) -> dict[int, float]:
    """Crank angle of each cylinder's firing TDC: evenly spaced in firing order."""
    order = [int(c) for c in firing_order]
    if len(order) == 0 or len(set(order)) != len(order):
        raise TimingError(f'firing_order must list distinct cylinders, got {firing_order!r}')
    step = CYCLE_DEG / len(order)
    return {c: i * step for i, c in enumerate(order)}


@dataclass(frozen=True)
class TimingParams:
    """Valve timing; defaults and ranges from parameters.SCHEMA (timing.*)."""
    firing_order: tuple = default('timing.firing_order')
    exhaust_open_deg: float = default('timing.exhaust_open_deg')     # cylinder-relative crank deg (module doc)
    exhaust_close_deg: float = default('timing.exhaust_close_deg')
    intake_open_deg: float = default('timing.intake_open_deg')
    intake_close_deg: float = default('timing.intake_close_deg')
    open_ref_fraction: float = default('timing.open_ref_fraction')   # lift fraction reached at open_deg
    close_ref_fraction: float = default('timing.close_ref_fraction') # lift fraction passed (falling) at close_deg
    max_late_deg: float = default('timing.max_late_deg')             # an opening later than this is skipped
    start_guard_deg: float = default('timing.start_guard_deg')       # first opening after sync lies >= this ahead
    overrides: dict = field(default_factory=dict)  # valve name -> {open_deg, close_deg}

    def __post_init__(self):
        check_fields(self, 'timing', TimingError, skip=('overrides',))
        cylinder_offsets(self.firing_order)
        for name, o in self.overrides.items():
            if not isinstance(o, dict) or set(o) - {'open_deg', 'close_deg'}:
                raise TimingError(f'timing override for {name!r} must be a mapping with open_deg/close_deg')

    @classmethod
    def from_dict(cls, d: dict | None) -> 'TimingParams':
        if d is None:
            return cls()
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise TimingError(f'TimingParams: unknown keys {sorted(unknown)}; known: {sorted(names)}')
        return cls(**d)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d['firing_order'] = list(self.firing_order)
        return d


@dataclass(frozen=True)
class ValveTiming:
    name: str
    cylinder: int
    kind: str
    open_deg: float     # absolute crank angle, 0..720
    close_deg: float    # absolute crank angle, 0..720


def build_valve_timing(names, params: TimingParams = TimingParams()) -> list[ValveTiming]:
    offs = cylinder_offsets(params.firing_order)
    out = []
    for n in names:
        cyl, kind = parse_valve_name(n)
        if cyl not in offs:
            raise TimingError(f'valve {n!r}: cylinder {cyl} is not in firing_order {params.firing_order}')
        o = params.overrides.get(n, {})
        op = float(o.get('open_deg', getattr(params, f'{kind}_open_deg')))
        cl = float(o.get('close_deg', getattr(params, f'{kind}_close_deg')))
        out.append(ValveTiming(n, cyl, kind, (op + offs[cyl]) % CYCLE_DEG, (cl + offs[cyl]) % CYCLE_DEG))
    return out


def crank_deg_per_s(rpm):
    return 6.0 * np.asarray(rpm, dtype=float)


@dataclass
class ScheduleDecision:
    """Result of one scheduler step (arrays over valves)."""
    start_open: np.ndarray      # bool: begin an opening now
    start_close: np.ndarray     # bool: begin a closing now
    missed_open: np.ndarray     # bool: an opening was skipped this step
    late_deg: np.ndarray        # crank deg the started transitions are late (0 where none / early)
    event_deg: np.ndarray       # absolute (0..720) commanded angle of the started/missed event, NaN else


class EventScheduler:
    """Decides, step by step, when each valve's transition starts (vectorised)."""

    def __init__(self, timings: list[ValveTiming], params: TimingParams = TimingParams()):
        self.timings = list(timings)
        self.params = params
        self.n = len(self.timings)
        self.open_deg = np.array([t.open_deg for t in self.timings], dtype=float)
        self.close_deg = np.array([t.close_deg for t in self.timings], dtype=float)
        # crank deg from an open event to its close event, and back
        self.open_to_close = np.mod(self.close_deg - self.open_deg, CYCLE_DEG)
        self.close_to_open = CYCLE_DEG - self.open_to_close
        self.unwrapped = None           # accumulated crank angle, deg
        self._last_crank = None
        self.pending = np.full(self.n, np.nan)       # unwrapped angle of the pending event
        self.pending_open = np.ones(self.n, dtype=bool)
        self.missed_count = np.zeros(self.n, dtype=int)
        self.late_close_count = np.zeros(self.n, dtype=int)

    # -- crank tracking -----------------------------------------------------
    def update_crank(self, crank_deg: float) -> float:
        """Feed the wrapped crank angle (0..720); returns the unwrapped angle."""
        c = float(crank_deg) % CYCLE_DEG
        if self.unwrapped is None:
            self.unwrapped = c
            self.resync(np.ones(self.n, dtype=bool))
        else:
            d = (c - self._last_crank + CYCLE_DEG / 2) % CYCLE_DEG - CYCLE_DEG / 2
            if d < 0:                         # the crank never runs backwards: ignore
                return self.unwrapped
            self.unwrapped += d
        self._last_crank = c
        return self.unwrapped

    def resync(self, mask, closed=True):
        """Re-arm valves in ``mask``: next event is the first opening ≥ start_guard ahead
        (``closed=True``), or the first closing ahead (a valve known to be open)."""
        mask = np.asarray(mask, dtype=bool)
        if self.unwrapped is None or not mask.any():
            return
        a = self.unwrapped
        ev = self.open_deg if closed else self.close_deg
        guard = self.params.start_guard_deg if closed else 0.0
        base = a - np.mod(a, CYCLE_DEG)
        e = base + ev
        e = np.where(e < a + guard, e + CYCLE_DEG, e)
        e = np.where(e < a + guard, e + CYCLE_DEG, e)
        self.pending[mask] = e[mask]
        self.pending_open[mask] = closed

    # -- the decision -------------------------------------------------------
    def step(self, crank_deg, rpm, dt, lead_open, lead_close, latched_closed, latched_open,
             can_open=None) -> ScheduleDecision:
        """One control step.

        lead_open/lead_close: per-valve plan time (s) from contact to the
        reference lift (NaN where no plan).  latched_*: per-valve bool.
        can_open: per-valve bool (plans present, supervisor allows); default all.
        """
        a = self.update_crank(crank_deg)
        n = self.n
        rate = float(crank_deg_per_s(rpm))
        lead = np.where(self.pending_open, lead_open, lead_close)
        has_plan = np.isfinite(lead)
        start = self.pending - np.where(has_plan, lead, 0.0) * rate
        half = 0.5 * rate * dt
        due = a >= start - half
        late = a - start
        latched_closed = np.asarray(latched_closed, dtype=bool)
        latched_open = np.asarray(latched_open, dtype=bool)
        ok = np.ones(n, dtype=bool) if can_open is None else np.asarray(can_open, dtype=bool)

        po = self.pending_open & due
        start_open = po & latched_closed & has_plan & ok & (late <= self.params.max_late_deg)
        missed = po & ~start_open & ((late > self.params.max_late_deg) | ~has_plan | ~ok)
        pc = ~self.pending_open & due
        start_close = pc & latched_open & has_plan

        event = np.where(start_open | missed | start_close, np.mod(self.pending, CYCLE_DEG), np.nan)
        late_out = np.where(start_open | start_close, np.maximum(late, 0.0), 0.0)
        self.late_close_count += (start_close & (late > self.params.max_late_deg)).astype(int)
        self.missed_count += missed.astype(int)

        # advance pending events
        self.pending = np.where(start_open, self.pending + self.open_to_close, self.pending)
        self.pending = np.where(missed, self.pending + CYCLE_DEG, self.pending)
        self.pending = np.where(start_close, self.pending + self.close_to_open, self.pending)
        self.pending_open = np.where(start_open, False, np.where(start_close, True, self.pending_open))
        return ScheduleDecision(start_open, start_close, missed, late_out, event)
