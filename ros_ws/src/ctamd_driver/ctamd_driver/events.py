"""Per-event metrics of valve transitions, accumulated step by step (no rclpy).

For every transition (start of the plan → the valve latched at the other
contact) the recorder measures, from the driver's measurements only:

- ``t_5_95``: the time between the lift's first crossing of 5 % and of 95 %
  of full lift (95 % then 5 % for a closing), interpolated between samples of
  the measured (encoder) lift;
- ``landing_velocity``: the plant's reported impact velocity of the first
  landing after the start (ActuatorState.last_impact_velocity when its
  impact_count increments); where the plant reports none, the observer's
  |velocity| in the step the valve latched;
- ``ohmic_loss``: ∫R·I² dt of the measured current (trapezoid, R of the
  driver's model), next to the plan's own ∫R·I² dt;
- ``supply_energy``: the energy drawn from the bus.  H-bridge and asymmetric
  half-bridge regenerate: ∫V·I dt (signed).  The single low-side switch
  applies s·V_bus (on) or −s·V_clamp (off, the clamp) in the current's sense s,
  so an average voltage V is a duty d = (s·V + V_clamp)/(V_bus + V_clamp) and
  the bus gives ∫ d·V_bus·|I| dt — nothing comes back, the clamp burns the rest;
- ``max_tracking_error``: max |reference lift − measured lift| (and the rms).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class EventMetrics:
    valve_index: int
    valve_name: str
    valve_kind: str
    direction: str
    method: str
    plan_speed_rpm: float
    engine_cycle: int
    engine_speed_rpm: float
    crank_angle_start_deg: float
    event_angle_deg: float         # commanded angle (reference lift), deg
    late_deg: float                # crank deg the start was late
    t_start: float                 # s (driver time)
    t_end: float
    t_5_95: float                  # s
    t_5_95_limit: float
    landing_velocity: float        # m/s
    landing_velocity_limit: float
    ohmic_loss: float              # J
    planned_ohmic_loss: float      # J
    supply_energy: float           # J
    max_tracking_error: float      # m
    completed: bool                # latched at the target contact
    safe_close: bool = False       # a supervisor-initiated closing
    note: str = ''
    rms_tracking_error: float = float('nan')   # m, over the transition's samples

    @property
    def t_5_95_ok(self) -> bool:
        return math.isfinite(self.t_5_95) and self.t_5_95 <= self.t_5_95_limit

    @property
    def landing_ok(self) -> bool:
        return math.isfinite(self.landing_velocity) and self.landing_velocity <= self.landing_velocity_limit

    @property
    def within_limits(self) -> bool:
        return self.completed and self.t_5_95_ok and self.landing_ok

    @property
    def ohmic_ratio(self) -> float:
        return self.ohmic_loss / self.planned_ohmic_loss if self.planned_ohmic_loss > 0 else float('nan')

    def as_dict(self) -> dict:
        d = asdict(self)
        d.update(t_5_95_ok=self.t_5_95_ok, landing_ok=self.landing_ok, within_limits=self.within_limits)
        return d


class EventRecorder:
    """Vectorised accumulators over valves; one open event per valve at a time."""

    def __init__(self, names, kinds, R: float, full_lift: float, single_switch: bool = False,
                 bus_voltage: float = 24.0, clamp_voltage: float = 24.0, current_sign: int = -1):
        self.names, self.kinds = list(names), list(kinds)
        n = self.n = len(self.names)
        self.R, self.full_lift = float(R), float(full_lift)
        self.single_switch = bool(single_switch)
        self.vbus, self.vclamp, self.sign = float(bus_voltage), float(clamp_voltage), int(current_sign)
        self.active = np.zeros(n, dtype=bool)
        self.opening = np.zeros(n, dtype=bool)
        self.ohmic = np.zeros(n)
        self.supply = np.zeros(n)
        self.max_err = np.zeros(n)
        self.sq_err = np.zeros(n)
        self.n_err = np.zeros(n, dtype=int)
        self.t_lo = np.full(n, np.nan)     # first crossing of the first level
        self.t_hi = np.full(n, np.nan)     # first crossing of the second level
        self.landing = np.full(n, np.nan)
        self.prev_lift = np.zeros(n)
        self.prev_t = np.zeros(n)
        self.prev_i = np.zeros(n)
        self.info: list[dict | None] = [None] * n

    def start(self, i: int, t: float, lift: float, current: float, opening: bool, **info):
        self.active[i] = True
        self.opening[i] = opening
        self.ohmic[i] = self.supply[i] = self.max_err[i] = self.sq_err[i] = 0.0
        self.n_err[i] = 0
        self.t_lo[i] = self.t_hi[i] = self.landing[i] = np.nan
        self.prev_lift[i], self.prev_t[i], self.prev_i[i] = lift, t, current
        self.info[i] = dict(info, t_start=t)

    def update(self, t, lift, lift_ref, current, applied_voltage, impact_velocity):
        """One measurement for all valves (only active ones accumulate).

        lift, lift_ref, current, applied_voltage: finite arrays; applied_voltage
        is what the drive applied over the step that ended at t;
        impact_velocity: |v| of a landing reported in this step, NaN if none.
        """
        idx = np.flatnonzero(self.active)
        if idx.size == 0:
            return
        y1 = lift[idx]
        y0 = self.prev_lift[idx]
        i1 = current[idx]
        i0 = self.prev_i[idx]
        t0 = self.prev_t[idx]
        h = t - t0
        self.ohmic[idx] += h * self.R * 0.5 * (i1 * i1 + i0 * i0)
        if self.single_switch:
            d = np.clip((self.sign * applied_voltage[idx] + self.vclamp) / (self.vbus + self.vclamp), 0.0, 1.0)
            pw = d * self.vbus * 0.5 * (np.abs(i1) + np.abs(i0))
        else:
            pw = applied_voltage[idx] * 0.5 * (i1 + i0)
        self.supply[idx] += h * pw
        err = lift_ref[idx] - y1
        self.max_err[idx] = np.maximum(self.max_err[idx], np.abs(err))
        self.sq_err[idx] += err * err
        self.n_err[idx] += 1
        op = self.opening[idx]
        fl = self.full_lift
        for k, i in enumerate(idx.tolist()):
            lo, hi = (0.05 * fl, 0.95 * fl) if op[k] else (0.95 * fl, 0.05 * fl)
            if self.t_lo[i] != self.t_lo[i]:          # NaN: first level not crossed yet
                c = self._cross1(op[k], y0[k], y1[k], lo, t0[k], t)
                if c is not None:
                    self.t_lo[i] = c
            if self.t_lo[i] == self.t_lo[i] and self.t_hi[i] != self.t_hi[i]:
                c = self._cross1(op[k], y0[k], y1[k], hi, t0[k], t)
                if c is not None:
                    self.t_hi[i] = c
            iv = impact_velocity[i]
            if iv == iv and self.landing[i] != self.landing[i]:
                self.landing[i] = iv
        self.prev_lift[idx] = y1
        self.prev_i[idx] = i1
        self.prev_t[idx] = t

    @staticmethod
    def _cross1(rising, y0, y1, level, t0, t1):
        hit = (y0 < level <= y1) if rising else (y0 > level >= y1)
        if not hit:
            return None
        frac = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
        return t0 + frac * (t1 - t0)

    def finish(self, i: int, t: float, completed: bool, fallback_landing_velocity=float('nan'),
               note='') -> EventMetrics:
        info = self.info[i] or {}
        self.active[i] = False
        land = self.landing[i]
        if not np.isfinite(land):
            land = abs(float(fallback_landing_velocity))
        m = EventMetrics(
            valve_index=i, valve_name=self.names[i], valve_kind=self.kinds[i],
            direction='open' if self.opening[i] else 'close',
            method=info.get('method', ''), plan_speed_rpm=float(info.get('plan_speed_rpm', np.nan)),
            engine_cycle=int(info.get('engine_cycle', 0)),
            engine_speed_rpm=float(info.get('engine_speed_rpm', np.nan)),
            crank_angle_start_deg=float(info.get('crank_angle_start_deg', np.nan)),
            event_angle_deg=float(info.get('event_angle_deg', np.nan)),
            late_deg=float(info.get('late_deg', 0.0)),
            t_start=float(info.get('t_start', np.nan)), t_end=float(t),
            t_5_95=float(self.t_hi[i] - self.t_lo[i]),
            t_5_95_limit=float(info.get('t_5_95_limit', np.nan)),
            landing_velocity=float(land),
            landing_velocity_limit=float(info.get('landing_velocity_limit', np.nan)),
            ohmic_loss=float(self.ohmic[i]),
            planned_ohmic_loss=float(info.get('planned_ohmic_loss', np.nan)),
            supply_energy=float(self.supply[i]),
            max_tracking_error=float(self.max_err[i]),
            completed=bool(completed), safe_close=bool(info.get('safe_close', False)), note=note,
            rms_tracking_error=float(np.sqrt(self.sq_err[i] / self.n_err[i])) if self.n_err[i] else float('nan'))
        self.info[i] = None
        return m
