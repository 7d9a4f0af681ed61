"""Analysis of a recorded suite run (pure: rosbags + numpy, no rclpy).

Two views of every valve transition:
- the driver's own reports (``valve_events``), and
- an independent recomputation from the plant's ``actuator/state`` trace:
  5–95 % time from the lift, landing velocity from the plant's recorded
  impact velocity, ohmic loss ∫R·I² dt and the energy drawn from the supply
  by the run's drive topology over the transition's energy window (from the
  first drive after the previous landing up to the next one).  Each is
  ctamd_model's: the same rules as the driver's own reports.
The two are matched by valve and start time so a run can check its driver.
"""
from __future__ import annotations

import bisect
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ctamd_model import (SuiteParams, TransitionLimits, TransitionMetrics, check_limits, ohmic_loss, supply_energy,
                         t_5_95)

from .bag_io import MODEL_KEY, open_reader


@dataclass
class Event:
    valve: str
    kind: str            # intake | exhaust
    direction: str       # open | close
    t_start: float       # s (sim time) the valve left its contact
    speed_rpm: float
    t_5_95: float        # s
    t_5_95_limit: float  # s
    landing_velocity: float  # m/s
    landing_limit: float     # m/s
    ohmic_loss: float    # J
    planned_ohmic_loss: float  # J (NaN when not known)
    supply_energy: float  # J
    tracking_error: float  # m (NaN when not known)
    method: str = ''

    @property
    def violations(self) -> dict:
        """ctamd_model.check_limits of the 5–95 % time and the landing velocity (no slack)."""
        m = TransitionMetrics(self.t_5_95, float('nan'), self.landing_velocity, self.ohmic_loss, self.supply_energy)
        return check_limits(m, TransitionLimits(self.t_5_95_limit, landing_velocity=self.landing_limit), 0.0)

    @property
    def t_ok(self):
        return 't_5_95' not in self.violations

    @property
    def landing_ok(self):
        return 'landing_velocity' not in self.violations

    @property
    def ok(self):
        return not self.violations


@dataclass
class Run:
    """The parts of a bag the analysis needs, as arrays."""
    path: Path
    params: SuiteParams
    valves: list
    t: np.ndarray            # (N,) s, actuator/state stamps
    lift: np.ndarray         # (N, V) m
    current: np.ndarray      # (N, V) A
    voltage: np.ndarray      # (N, V) V
    seated: np.ndarray       # (N, V) bool
    at_stop: np.ndarray      # (N, V) bool
    impact_v: np.ndarray     # (N, V) m/s, last impact velocity
    impacts: np.ndarray      # (N, V) impact count
    engine_t: np.ndarray     # (M,) s
    speed: np.ndarray        # (M,) rpm
    crank: np.ndarray        # (M,) deg
    reported: list           # Event from valve_events
    plans: list              # dicts of planned trajectories
    counts: dict             # topic → messages in the bag
    profile_start: float = float('nan')   # s, stamp of the first engine/command: when the profile/trace began


def _stamp(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def load_run(path: str | Path, params: SuiteParams | None = None) -> Run:
    path = Path(path)
    cols = defaultdict(list)
    eng = defaultdict(list)
    reported, plans, counts = [], [], {}
    profile_start = float('nan')
    with open_reader(path) as r:
        if params is None:
            params = _params_from_bag(r)
        lim = params.limits
        counts = {c.topic: c.msgcount for c in r.connections}
        valves = None
        for conn, _, raw in r.messages():
            topic = conn.topic.lstrip('/')
            if topic.endswith('actuator/state'):
                m = r.deserialize(raw, conn.msgtype)
                if valves is None:
                    valves = list(m.valve_names)
                cols['t'].append(_stamp(m.header))
                for f in ('lift', 'current', 'voltage', 'seated', 'at_stop', 'last_impact_velocity', 'impact_count'):
                    cols[f].append(getattr(m, f))
            elif topic.endswith('engine/state'):
                m = r.deserialize(raw, conn.msgtype)
                eng['t'].append(_stamp(m.header))
                eng['speed'].append(m.speed_rpm)
                eng['crank'].append(m.crank_angle_deg)
            elif topic.endswith('valve_events'):
                m = r.deserialize(raw, conn.msgtype)
                reported.append(Event(
                    m.valve_name, m.valve_kind, m.direction, m.start.sec + m.start.nanosec * 1e-9, m.engine_speed_rpm,
                    m.t_5_95, m.t_5_95_limit or lim.t_5_95(m.engine_speed_rpm), m.landing_velocity,
                    m.landing_velocity_limit or lim.landing_velocity_max, m.ohmic_loss, m.planned_ohmic_loss,
                    m.supply_energy, m.max_tracking_error, m.method))
            elif topic.endswith('engine/command') and profile_start != profile_start:
                profile_start = _stamp(r.deserialize(raw, conn.msgtype).header)
            elif topic.endswith('planned_trajectory'):
                m = r.deserialize(raw, conn.msgtype)
                plans.append({'kind': m.valve_kind, 'direction': m.direction, 'method': m.method,
                              'speed_rpm': m.engine_speed_rpm, 'time': np.array(m.time),
                              'lift': np.array(m.lift), 'current': np.array(m.current),
                              'voltage': np.array(m.voltage), 'ohmic_loss': m.metrics.ohmic_loss})
    if not cols['t'] and not reported:
        raise ValueError(f'{path}: no actuator/state messages and no valve events to analyse')
    if not cols['t']:            # events only (no plant trace recorded): nothing to recompute
        valves = sorted({e.valve for e in reported})
        cols.update({f: np.zeros((0, len(valves))) for f in
                     ('lift', 'current', 'voltage', 'seated', 'at_stop', 'last_impact_velocity', 'impact_count')})
    a = {k: np.asarray(v) for k, v in cols.items()}
    return Run(path, params, valves, a['t'], a['lift'], a['current'], a['voltage'], a['seated'].astype(bool),
               a['at_stop'].astype(bool), a['last_impact_velocity'], a['impact_count'],
               np.asarray(eng['t']), np.asarray(eng['speed']), np.asarray(eng['crank']),
               reported, plans, counts, profile_start)


def _params_from_bag(reader) -> SuiteParams:
    """The model the run used (the recorder stores it in custom_data), else defaults."""
    for r in reader.readers:
        meta = getattr(getattr(r, 'storage', None), 'metadata', None)   # rosbag2 metadata.yaml
        text = ((meta.custom if meta else None) or {}).get(MODEL_KEY)
        if text:
            return SuiteParams.from_dict(yaml.safe_load(text))
    return SuiteParams()


def valve_kind(name: str) -> str:
    return 'exhaust' if 'exhaust' in name else 'intake'


def full_rate_segments(t: np.ndarray, gap_factor: float = 1.5) -> list[slice]:
    """The runs of samples one control step apart (a windowed bag: the windows; else the whole trace)."""
    if len(t) < 2:
        return [slice(0, len(t))] if len(t) else []
    dt = np.diff(t)
    step = float(np.min(dt[dt > 0])) if np.any(dt > 0) else 0.0
    cuts = np.nonzero(dt > gap_factor * step)[0] + 1
    edges = [0, *cuts.tolist(), len(t)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:]) if b - a > 1]


def recompute_events(run: Run, drive_threshold: float = 0.05) -> list[Event]:
    """Transitions found in the plant trace, with their measured metrics.

    A windowed bag (full-rate samples only in windows) is cut at its gaps: a
    transition counts only if its whole energy window lies in one full-rate
    window (the drive off before it, or the previous landing in the window; the
    current died away before the window ends).
    """
    segments = full_rate_segments(run.t)
    windowed = len(segments) > 1
    events = []
    for seg in segments:
        events += _recompute(run, seg, drive_threshold, strict=windowed)
    events.sort(key=lambda ev: (ev.t_start, ev.valve))
    return events


def _recompute(run: Run, seg: slice, drive_threshold: float, strict: bool) -> list[Event]:
    p, lim = run.params.actuator, run.params.limits
    speed_at = lambda t: float(np.interp(t, run.engine_t, run.speed)) if len(run.engine_t) else float('nan')  # noqa: E731
    t = run.t[seg]
    events = []
    for j, name in enumerate(run.valves):
        latched = run.seated[seg, j] | run.at_stop[seg, j]
        current, voltage, lift = run.current[seg, j], run.voltage[seg, j], run.lift[seg, j]
        # Departures: latched at k, free at k+1.  Landings: free at k, latched at k+1.
        dep = np.nonzero(latched[:-1] & ~latched[1:])[0]
        land = np.nonzero(~latched[:-1] & latched[1:])[0] + 1
        drive = np.abs(current) > drive_threshold
        prev_land = None
        for i, d in enumerate(dep):
            after = land[land > d]
            if after.size == 0:
                break  # the run (or window) ended mid-transition
            e = after[0]
            opening = bool(run.seated[seg, j][d])
            # Energy window: from the first drive after the previous landing up
            # to (not including) the next transition's first drive.
            lo = 0 if prev_land is None else prev_land
            prev_land = e
            if strict and lo == 0 and drive[0]:
                continue  # the drive was on when the window began: its start is not in the bag
            w0 = lo + int(np.argmax(drive[lo:d + 1])) if drive[lo:d + 1].any() else d
            stop = dep[i + 1] + 1 if i + 1 < dep.size else len(t)
            w1 = _next_drive_start(drive, e, stop)
            if strict and w1 == len(t) and drive[-1]:
                continue  # still driven when the window ended
            # the steps into samples w0 .. w1-1: a sample's voltage is the drive's over the step into it
            sl = slice(max(w0 - 1, 0), w1)
            ohm = float(ohmic_loss(p, t[sl], current[sl]))
            sup = float(supply_energy(run.params.drive, t[sl], voltage[sl], current[sl], held=True))
            ts = float(t_5_95(t[d:e + 1], lift[d:e + 1], p.full_lift, opening))
            rpm = speed_at(t[d])
            events.append(Event(name, valve_kind(name), 'open' if opening else 'close', float(t[d]), rpm,
                                ts, lim.t_5_95(rpm) if rpm > 0 else float('nan'),
                                float(run.impact_v[seg, j][e]), lim.landing_velocity_max, ohm, float('nan'), sup,
                                float('nan')))
    return events


def _next_drive_start(drive, k, stop):
    """First index in [k, stop) where the drive switches on after the current
    at k has died away; ``stop`` if it never does."""
    idle = np.nonzero(~drive[k:stop])[0]
    if not idle.size:
        return stop
    k += int(idle[0])
    on = np.nonzero(drive[k:stop])[0]
    return k + int(on[0]) if on.size else stop


def match_events(reported: list[Event], measured: list[Event], tol: float = 2e-3):
    """Pairs (reported, measured) of the same valve and direction starting within tol seconds: each report
    takes the nearest measured transition not taken yet (sorted and bisected: a drive cycle has ~10⁵ reports)."""
    pairs, pool = [], defaultdict(list)
    for m in sorted(measured, key=lambda m: m.t_start):
        pool[(m.valve, m.direction)].append(m)
    starts = {k: [m.t_start for m in v] for k, v in pool.items()}
    taken = {k: [False] * len(v) for k, v in pool.items()}
    for r in reported:
        key = (r.valve, r.direction)
        if key not in pool:
            continue
        ts, used = starts[key], taken[key]
        i = bisect.bisect_left(ts, r.t_start - tol)
        best = None
        while i < len(ts) and ts[i] <= r.t_start + tol:
            if not used[i] and (best is None or abs(ts[i] - r.t_start) < abs(ts[best] - r.t_start)):
                best = i
            i += 1
        if best is not None:
            used[best] = True
            pairs.append((r, pool[key][best]))
    return pairs


def speed_groups(events: list[Event], step: float = 250.0):
    """Events grouped by engine speed rounded to ``step`` rpm."""
    groups = defaultdict(list)
    for e in events:
        if np.isfinite(e.speed_rpm):
            groups[round(e.speed_rpm / step) * step].append(e)
    return dict(sorted(groups.items()))


def summary(events: list[Event], n_valves: int, step: float = 250.0) -> list[dict]:
    """Per-speed summary: limits, mean loss per transition, energy per cycle and power.

    An engine cycle (720° crank, 120/rpm s) holds one opening and one closing
    per valve, so the energy per valve per cycle is the mean opening plus the
    mean closing energy, and power is that over the cycle time.
    """
    rows = []
    for rpm, evs in speed_groups(events, step).items():
        by_dir = defaultdict(list)
        for e in evs:
            by_dir[e.direction].append(e)
        e_open = np.mean([e.ohmic_loss for e in by_dir['open']]) if by_dir['open'] else float('nan')
        e_close = np.mean([e.ohmic_loss for e in by_dir['close']]) if by_dir['close'] else float('nan')
        s_open = np.mean([e.supply_energy for e in by_dir['open']]) if by_dir['open'] else float('nan')
        s_close = np.mean([e.supply_energy for e in by_dir['close']]) if by_dir['close'] else float('nan')
        cycle = 120.0 / rpm
        per_valve = e_open + e_close
        rows.append({
            'speed_rpm': rpm, 'events': len(evs), 'passed': sum(e.ok for e in evs),
            't_5_95_max_ms': 1e3 * max(e.t_5_95 for e in evs),
            't_5_95_limit_ms': 1e3 * min(e.t_5_95_limit for e in evs),
            'landing_max_m_s': max(e.landing_velocity for e in evs),
            'ohmic_open_mJ': 1e3 * e_open, 'ohmic_close_mJ': 1e3 * e_close,
            'energy_per_valve_cycle_mJ': 1e3 * per_valve,
            'supply_per_valve_cycle_mJ': 1e3 * (s_open + s_close),
            'power_per_valve_W': per_valve / cycle,
            'power_engine_W': n_valves * per_valve / cycle,
        })
    return rows


def event_rows(events: list[Event]) -> list[dict]:
    rows = []
    for e in events:       # (a drive cycle has ~10^5 events: the limits checked once each, no deep copy)
        d = dict(vars(e))
        v = e.violations
        d.update(t_ok='t_5_95' not in v, landing_ok='landing_velocity' not in v, ok=not v)
        rows.append(d)
    return rows


# -- drive-cycle energy ------------------------------------------------------------------------------

# Speed bands of the drive-cycle energy table, rpm: [lo, hi) each.
BAND_EDGES = (1000.0, 2500.0, 4000.0, 5500.0)
BAND_NAMES = ('idle', 'low', 'mid', 'high', 'top')


def band_of(rpm, edges=BAND_EDGES) -> np.ndarray:
    """Index of each speed's band (0 .. len(edges)); NaN speeds get -1."""
    rpm = np.asarray(rpm, dtype=float)
    return np.where(np.isfinite(rpm), np.searchsorted(np.asarray(edges), rpm, side='right'), -1)


def band_label(i: int, edges=BAND_EDGES) -> str:
    lo = 0.0 if i == 0 else edges[i - 1]
    name = BAND_NAMES[i] if len(edges) == len(BAND_NAMES) - 1 else f'band {i}'
    return f'{name} <{edges[0]:.0f}' if i == 0 else (f'{name} >{lo:.0f}' if i == len(edges) else
                                                       f'{name} {lo:.0f}-{edges[i]:.0f}')


def time_in_bands(engine_t, speed, edges=BAND_EDGES) -> np.ndarray:
    """Engine time (s) spent in each band: each engine-state sample holds until the next."""
    engine_t, speed = np.asarray(engine_t, float), np.asarray(speed, float)
    out = np.zeros(len(edges) + 1)
    if len(engine_t) < 2:
        return out
    np.add.at(out, band_of(speed[:-1], edges), np.diff(engine_t))
    return out


def band_energy(events: list[Event], engine_t, speed, edges=BAND_EDGES) -> list[dict]:
    """Per speed band, then a 'total' row: engine time, transitions, the valve train's electrical energy
    (drawn from the supply, topology-aware: the sum of the events' supply energies; the valves are latched
    at zero current between transitions) and ohmic loss, and the mean power over the band's time.

    An event belongs to the band of the engine speed at its start.
    """
    times = time_in_bands(engine_t, speed, edges)
    idx = band_of([e.speed_rpm for e in events], edges)
    sup = np.array([e.supply_energy for e in events], float)
    ohm = np.array([e.ohmic_loss for e in events], float)
    rows = []
    for i in range(len(edges) + 1):
        sel = idx == i
        rows.append(_energy_row(band_label(i, edges), times[i], int(sel.sum()), sup[sel], ohm[sel]))
    rows.append(_energy_row('total', float(times.sum()), len(events), sup, ohm))
    return rows


def _energy_row(band, time_s, n, sup, ohm) -> dict:
    e, o = float(np.nansum(sup)), float(np.nansum(ohm))
    return {'band': band, 'time_s': float(time_s), 'events': n, 'supply_energy_J': e, 'ohmic_loss_J': o,
            'mean_power_W': e / time_s if time_s > 0 else float('nan'),
            'mean_ohmic_power_W': o / time_s if time_s > 0 else float('nan')}


def energy_series(events: list[Event], t_end: float, bin_s: float = 1.0, t0: float = 0.0):
    """(bin starts, supply energy per bin J, cumulative supply energy J at the bin ends, mean power per bin W)
    over [0, t_end) of time since ``t0``; the last bin may be shorter (it ends at t_end)."""
    n = max(int(np.ceil(t_end / bin_s)), 1)
    per_bin = np.zeros(n)
    ts = np.array([e.t_start for e in events], float) - t0
    sup = np.nan_to_num(np.array([e.supply_energy for e in events], float))
    k = np.clip((ts // bin_s).astype(int), 0, n - 1) if ts.size else np.zeros(0, int)
    np.add.at(per_bin, k, sup)
    starts = np.arange(n) * bin_s
    width = np.maximum(np.minimum(starts + bin_s, t_end) - starts, 1e-12)    # the last bin ends at t_end
    return starts, per_bin, np.cumsum(per_bin), per_bin / width


def cross_check(pairs) -> dict:
    """Largest differences between the driver's reports and the full-rate windows' recomputation."""
    def worst(f, rel=False):
        d = [abs(f(r) - f(m)) / (max(abs(f(m)), 1e-9) if rel else 1.0) for r, m in pairs]
        return max(d) if d else float('nan')
    return {'pairs': len(pairs),
            't_5_95_s': worst(lambda e: e.t_5_95),
            'landing_velocity_m_s': worst(lambda e: e.landing_velocity),
            'ohmic_loss_J': worst(lambda e: e.ohmic_loss),
            'ohmic_loss_rel': worst(lambda e: e.ohmic_loss, rel=True),
            'supply_energy_J': worst(lambda e: e.supply_energy)}
