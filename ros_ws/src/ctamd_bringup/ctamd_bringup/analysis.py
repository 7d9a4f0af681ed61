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

from collections import defaultdict
from dataclasses import asdict, dataclass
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


def _stamp(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def load_run(path: str | Path, params: SuiteParams | None = None) -> Run:
    path = Path(path)
    cols = defaultdict(list)
    eng = defaultdict(list)
    reported, plans, counts = [], [], {}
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
            elif topic.endswith('planned_trajectory'):
                m = r.deserialize(raw, conn.msgtype)
                plans.append({'kind': m.valve_kind, 'direction': m.direction, 'method': m.method,
                              'speed_rpm': m.engine_speed_rpm, 'time': np.array(m.time),
                              'lift': np.array(m.lift), 'current': np.array(m.current),
                              'voltage': np.array(m.voltage), 'ohmic_loss': m.metrics.ohmic_loss})
    if not cols['t']:
        raise ValueError(f'{path}: no actuator/state messages to analyse')
    a = {k: np.asarray(v) for k, v in cols.items()}
    return Run(path, params, valves, a['t'], a['lift'], a['current'], a['voltage'], a['seated'].astype(bool),
               a['at_stop'].astype(bool), a['last_impact_velocity'], a['impact_count'],
               np.asarray(eng['t']), np.asarray(eng['speed']), np.asarray(eng['crank']),
               reported, plans, counts)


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


def recompute_events(run: Run, drive_threshold: float = 0.05) -> list[Event]:
    """Transitions found in the plant trace, with their measured metrics."""
    p, lim = run.params.actuator, run.params.limits
    speed_at = lambda t: float(np.interp(t, run.engine_t, run.speed)) if len(run.engine_t) else float('nan')  # noqa: E731
    events = []
    for j, name in enumerate(run.valves):
        latched = run.seated[:, j] | run.at_stop[:, j]
        # Departures: latched at k, free at k+1.  Landings: free at k, latched at k+1.
        dep = np.nonzero(latched[:-1] & ~latched[1:])[0]
        land = np.nonzero(~latched[:-1] & latched[1:])[0] + 1
        drive = np.abs(run.current[:, j]) > drive_threshold
        prev_land = 0
        for i, d in enumerate(dep):
            after = land[land > d]
            if after.size == 0:
                break  # the run ended mid-transition
            e = after[0]
            opening = bool(run.seated[d, j])
            # Energy window: from the first drive after the previous landing up
            # to (not including) the next transition's first drive.
            w0 = prev_land + int(np.argmax(drive[prev_land:d + 1])) if drive[prev_land:d + 1].any() else d
            stop = dep[i + 1] + 1 if i + 1 < dep.size else len(run.t)
            w1 = _next_drive_start(drive, e, stop)
            # the steps into samples w0 .. w1-1: a sample's voltage is the drive's over the step into it
            sl = slice(max(w0 - 1, 0), w1)
            ohm = float(ohmic_loss(p, run.t[sl], run.current[sl, j]))
            sup = float(supply_energy(run.params.drive, run.t[sl], run.voltage[sl, j], run.current[sl, j], held=True))
            ts = float(t_5_95(run.t[d:e + 1], run.lift[d:e + 1, j], p.full_lift, opening))
            rpm = speed_at(run.t[d])
            events.append(Event(name, valve_kind(name), 'open' if opening else 'close', float(run.t[d]), rpm,
                                ts, lim.t_5_95(rpm) if rpm > 0 else float('nan'),
                                float(run.impact_v[e, j]), lim.landing_velocity_max, ohm, float('nan'), sup,
                                float('nan')))
            prev_land = e
    events.sort(key=lambda ev: (ev.t_start, ev.valve))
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
    """Pairs (reported, measured) of the same valve and direction starting within tol seconds."""
    pairs, pool = [], defaultdict(list)
    for m in measured:
        pool[(m.valve, m.direction)].append(m)
    for r in reported:
        cands = pool[(r.valve, r.direction)]
        best = min(cands, key=lambda m: abs(m.t_start - r.t_start), default=None)
        if best is not None and abs(best.t_start - r.t_start) <= tol:
            cands.remove(best)
            pairs.append((r, best))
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
    for e in events:
        d = asdict(e)
        d.update(t_ok=e.t_ok, landing_ok=e.landing_ok, ok=e.ok)
        rows.append(d)
    return rows
