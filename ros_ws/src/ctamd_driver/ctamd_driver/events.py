"""Per-event metrics of valve transitions, accumulated step by step (no rclpy).

For every transition (start of the plan → the valve latched at the other
contact) the recorder measures, from the driver's measurements only, with
ctamd_model's TransitionRecorder (the suite's one 5–95 % rule, ohmic and
supply energy per topology):

- ``t_5_95``: the time between the lift's first crossing of 5 % and of 95 %
  of full lift (95 % then 5 % for a closing), interpolated between samples of
  the measured (encoder) lift;
- ``landing_velocity``: the plant's reported impact velocity of the first
  landing after the start (ActuatorState.last_impact_velocity when its
  impact_count increments); where the plant reports none, the observer's
  |velocity| in the step the valve latched;
- ``ohmic_loss``: ∫R·I² dt of the measured current (trapezoid, R of the
  driver's model), next to the plan's own ∫R·I² dt;
- ``supply_energy``: the energy drawn from the bus (ctamd_model.energy).
  H-bridge and asymmetric half-bridge regenerate: ∫V·I dt (signed).  The
  single low-side switch runs at duty d = (s·V + V_clamp)/(V_bus + V_clamp) and
  the bus gives ∫ d·V_bus·|I| dt — nothing comes back, the clamp burns the rest;
- ``max_tracking_error``: max |reference lift − measured lift| (and the rms).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ctamd_model import DriveParams, TransitionLimits, TransitionMetrics, TransitionRecorder, check_limits


def start_labels(info: dict) -> dict:
    """The EventMetrics fields known when a transition starts (its plan, speed, angles, limits),
    from the start's info dict (what is missing is NaN / 0 / '')."""
    f = lambda k, d=np.nan: float(info.get(k, d))      # noqa: E731
    return dict(method=info.get('method', ''), plan_speed_rpm=f('plan_speed_rpm'),
                engine_cycle=int(info.get('engine_cycle', 0)), engine_speed_rpm=f('engine_speed_rpm'),
                crank_angle_start_deg=f('crank_angle_start_deg'), event_angle_deg=f('event_angle_deg'),
                late_deg=f('late_deg', 0.0), t_start=f('t_start'), t_5_95_limit=f('t_5_95_limit'),
                landing_velocity_limit=f('landing_velocity_limit'), planned_ohmic_loss=f('planned_ohmic_loss'))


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
    def transition(self) -> TransitionMetrics:
        return TransitionMetrics(self.t_5_95, self.t_end - self.t_start, self.landing_velocity, self.ohmic_loss,
                                 self.supply_energy)

    @property
    def violations(self) -> dict:
        """ctamd_model.check_limits of the measured 5–95 % time and landing velocity (no slack)."""
        return check_limits(self.transition, TransitionLimits(self.t_5_95_limit,
                                                              landing_velocity=self.landing_velocity_limit), 0.0)

    @property
    def t_5_95_ok(self) -> bool:
        return 't_5_95' not in self.violations

    @property
    def landing_ok(self) -> bool:
        return 'landing_velocity' not in self.violations

    @property
    def within_limits(self) -> bool:
        return self.completed and not self.violations

    @property
    def ohmic_ratio(self) -> float:
        return self.ohmic_loss / self.planned_ohmic_loss if self.planned_ohmic_loss > 0 else float('nan')

    def as_dict(self) -> dict:
        d = asdict(self)
        v = self.violations
        d.update(t_5_95_ok='t_5_95' not in v, landing_ok='landing_velocity' not in v,
                 within_limits=self.completed and not v)
        return d


class EventRecorder:
    """Vectorised accumulators over valves; one open event per valve at a time.

    The transition metrics are ctamd_model's TransitionRecorder; this adds the
    tracking error, the landing velocity the plant reports and the event's labels."""

    def __init__(self, names, kinds, R: float, full_lift: float, single_switch: bool = False,
                 bus_voltage: float = 24.0, clamp_voltage: float = 24.0, current_sign: int = -1):
        self.names, self.kinds = list(names), list(kinds)
        n = self.n = len(self.names)
        drive = DriveParams(bus_voltage=bus_voltage, clamp_voltage=clamp_voltage, current_sign=int(current_sign),
                            topology='single_switch' if single_switch else 'h_bridge')
        self.metrics = TransitionRecorder(n, R, full_lift, drive)
        self.max_err = np.zeros(n)
        self.sq_err = np.zeros(n)
        self.n_err = np.zeros(n, dtype=int)
        self.landing = np.full(n, np.nan)
        self.info: list[dict | None] = [None] * n

    @property
    def active(self) -> np.ndarray:
        return self.metrics.active

    @property
    def ohmic(self) -> np.ndarray:
        """∫R·I² dt so far per valve, J."""
        return self.metrics.ohmic

    @property
    def supply(self) -> np.ndarray:
        """Bus energy so far per valve, J."""
        return self.metrics.supply

    def start(self, i: int, t: float, lift: float, current: float, opening: bool, **info):
        self.metrics.start(i, t, lift, current, opening)
        self.max_err[i] = self.sq_err[i] = 0.0
        self.n_err[i] = 0
        self.landing[i] = np.nan
        self.info[i] = dict(info, t_start=t)

    def update(self, t, lift, lift_ref, current, applied_voltage, impact_velocity):
        """One measurement for all valves (only active ones accumulate).

        lift, lift_ref, current, applied_voltage: finite arrays; applied_voltage
        is what the drive applied over the step that ended at t;
        impact_velocity: |v| of a landing reported in this step, NaN if none.
        """
        idx = self.metrics.update(t, lift, current, applied_voltage)
        if idx.size == 0:
            return
        err = lift_ref[idx] - lift[idx]
        self.max_err[idx] = np.maximum(self.max_err[idx], np.abs(err))
        self.sq_err[idx] += err * err
        self.n_err[idx] += 1
        iv = impact_velocity[idx]
        first = ~np.isnan(iv) & np.isnan(self.landing[idx])
        if first.any():
            self.landing[idx[first]] = iv[first]

    def finish(self, i: int, t: float, completed: bool, fallback_landing_velocity=float('nan'),
               note='') -> EventMetrics:
        info = self.info[i] or {}
        land = self.landing[i]
        if not np.isfinite(land):
            land = abs(float(fallback_landing_velocity))
        tm = self.metrics.finish(i, t, land)
        opening = bool(self.metrics.opening[i])
        m = EventMetrics(
            valve_index=i, valve_name=self.names[i], valve_kind=self.kinds[i],
            direction='open' if opening else 'close',
            **start_labels(info), t_end=float(t), t_5_95=tm.t_5_95, landing_velocity=tm.landing_velocity,
            ohmic_loss=tm.ohmic_loss, supply_energy=tm.supply_energy,
            max_tracking_error=float(self.max_err[i]),
            completed=bool(completed), safe_close=bool(info.get('safe_close', False)), note=note,
            rms_tracking_error=float(np.sqrt(self.sq_err[i] / self.n_err[i])) if self.n_err[i] else float('nan'))
        self.info[i] = None
        return m
