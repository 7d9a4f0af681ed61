"""Plans: validation, resampling at the control step, the per-speed store, re-plan policy.

A *plan* is one sampled valve transition (ValveTrajectory): time from 0 when
the valve leaves its contact, angle/velocity/acceleration/lift/current/voltage.

Safe behaviour when the planner is down or errs (documented contract)
--------------------------------------------------------------------
- A plan made for engine speed n₀ is valid at any speed n ≤ n₀: its 5–95 %
  time (≤ limit(n₀)) is below limit(n) = limit(n₀)·n₀/n, its landing velocity
  is speed-independent, and events are scheduled by the plan's own timing.
  Such a plan *covers* n.  The store serves the covering plan with the lowest
  speed (the least ohmic loss among the valid ones).
- An **opening** needs covering plans for both directions of its valve kind;
  without them the opening is skipped (counted), the valve stays latched closed
  (the safe state) and the driver reports ``no covering plan``.
- A **closing** always takes the best close plan available (covering if there
  is one, otherwise the fastest one kept), because closing is the way to the
  safe state.  The fastest plan is never evicted.
- A *provisional* plan (the planner's fallback or unpolished in-between plan
  for a speed, valid there) is used like any other until the exact plan of
  that speed arrives and replaces it (same speed); the re-plan policy asks for
  it again, with back-off, while the plan it would use is provisional.
- A plan that fails validation is rejected with a reason and counted; the
  store keeps its previous plans.  Plans made with another model (a params
  digest other than the driver's, or none) are rejected unless the digest
  check is disabled, and so are plans whose current does not produce their
  motion under the model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ctamd_model import ActuatorParams, DriveParams, ValveLimits, landing_velocity, lift, ohmic_loss
from ctamd_model import external_torque as torque_left_over   # 'external_torque' names a parameter here
from ctamd_model.metrics import t_5_95

from .parameters import default
from .timing import DIRECTIONS, KINDS


class PlanError(ValueError):
    """A plan failed validation; the message names the check."""


CHANNELS = ('theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage')
COLUMN = {c: k for k, c in enumerate(CHANNELS)}      # a channel's column in Plan.table


class PlanSample(NamedTuple):
    """One plan sample at the control step (like JTC's sampled trajectory point)."""
    time: float       # s from the plan's start
    theta_m: float    # rad
    omega_m: float    # rad/s
    alpha_m: float    # rad/s²
    lift: float       # m
    current: float    # A
    voltage: float    # V


@dataclass
class Plan:
    valve_kind: str
    direction: str
    engine_speed_rpm: float
    time: np.ndarray
    theta_m: np.ndarray
    omega_m: np.ndarray
    alpha_m: np.ndarray
    lift: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    method: str = ''
    topology: str = ''
    params_digest: str = ''
    ohmic_loss: float = float('nan')        # J, plan metric (recomputed if NaN)
    t_5_95: float = float('nan')            # s
    landing_velocity: float = float('nan')  # m/s
    provisional: bool = False               # the planner's fallback/unpolished plan: an exact one is coming
    # filled by resample(): rows at the control step, columns = CHANNELS, and the same rows as PlanSamples
    table: np.ndarray | None = field(default=None, repr=False)
    samples: tuple = field(default=(), repr=False)
    dt: float = float('nan')
    lead_open: float = float('nan')   # s from contact to the reference lift (set by store)
    lead_close: float = float('nan')
    # per table row, the external torque the plan counts on (the gas force an exhaust
    # opening was planned against), N·m; None if negligible (set by store)
    ext_torque: np.ndarray | None = field(default=None, repr=False)

    @property
    def opening(self) -> bool:
        return self.direction == 'open'

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    @property
    def key(self):
        return (self.valve_kind, self.direction)

    @classmethod
    def from_arrays(cls, valve_kind, direction, engine_speed_rpm, time, theta_m, omega_m, alpha_m,
                    lift, current, voltage, **kw) -> 'Plan':
        arr = lambda a: np.array(a, dtype=float).ravel()  # noqa: E731
        return cls(str(valve_kind), str(direction), float(engine_speed_rpm), arr(time), arr(theta_m),
                   arr(omega_m), arr(alpha_m), arr(lift), arr(current), arr(voltage), **kw)

    def time_to_lift(self, fraction: float, full_lift: float) -> float:
        """Plan time at which the lift passes fraction·full_lift (rising for open, falling for close)."""
        level = fraction * full_lift
        y = self.lift - level
        s = y >= 0 if self.opening else y <= 0
        idx = np.nonzero(s)[0]
        if idx.size == 0:
            return float('nan')
        i = int(idx[0])
        if i == 0:
            return float(self.time[0])
        y0, y1 = self.lift[i - 1], self.lift[i]
        return float(self.time[i - 1] + (level - y0) * (self.time[i] - self.time[i - 1]) / (y1 - y0))

    @property
    def n_samples(self) -> int:
        """Rows of the resampled table (one per control step)."""
        return self.table.shape[0]

    def column(self, channel: str) -> np.ndarray:
        """One channel of the resampled table, per control step."""
        return self.table[:, COLUMN[channel]]

    def sample(self, j: int) -> PlanSample:
        """The plan at control step j; before the start the first sample, after the end the last."""
        return self.samples[min(max(j, 0), len(self.samples) - 1)]

    def resample(self, dt: float):
        """Tabulate the channels at t = j·dt, j = 0..ceil(duration/dt) (linear interpolation)."""
        n = int(math.floor(self.duration / dt + 1e-9)) + 1
        t = np.arange(n) * dt + self.time[0]
        cols = [np.interp(t, self.time, getattr(self, c)) for c in CHANNELS]
        self.table = np.stack(cols, axis=1)
        self.dt = float(dt)
        self.samples = tuple(PlanSample(float(tj), *row) for tj, row in zip(t, self.table.tolist()))
        return self


TORQUE_TOL_FRAC = 0.05     # of Kc: J·α − T_c − k_f·I a plan may leave unexplained (planner plans: ~1e-12)


def validate_plan(plan: Plan, actuator: ActuatorParams, drive: DriveParams, limits: ValveLimits,
                  digest: str = '', lift_tol_frac: float = 0.02, voltage_tol: float = 0.02,
                  sign_tol: float = 0.05, torque_tol_frac: float = TORQUE_TOL_FRAC,
                  external_torque: float = 0.0) -> Plan:
    """Check a plan; return it or raise PlanError naming the failed check.

    Checks: kind/direction names, finite positive speed, ≥ 3 samples of equal
    size in every channel, all finite, time from 0 strictly increasing, lift
    consistent with the angle, start and end at the right contacts (within
    ``lift_tol_frac`` of full lift), |I| ≤ current limit, |V| ≤ bus·(1+tol),
    one current sign for one-sign drives, 5–95 % time ≤ the limit at the plan's
    speed, landing velocity ≤ the limit, the current agreeing with the motion
    under the model (|J·α − T_c − k_f·I| ≤ ``torque_tol_frac``·Kc +
    ``external_torque``, the torque the plan may count on, e.g. a known gas
    force) and, when ``digest`` is given, the plan's params digest equal to it
    (a plan without one is rejected: ``digest=''`` disables the check).
    """
    if plan.valve_kind not in KINDS:
        raise PlanError(f'unknown valve kind {plan.valve_kind!r}')
    if plan.direction not in DIRECTIONS:
        raise PlanError(f'unknown direction {plan.direction!r}')
    rpm = plan.engine_speed_rpm
    if not (isinstance(rpm, (int, float)) and math.isfinite(rpm) and rpm > 0):
        raise PlanError(f'engine_speed_rpm must be finite and > 0, got {rpm!r}')
    if digest and plan.params_digest != digest:
        raise PlanError(f'params digest {plan.params_digest or "(none)"} differs from the driver model {digest}')
    n = plan.time.size
    if n < 3:
        raise PlanError(f'plan has {n} samples, need >= 3')
    for c in CHANNELS:
        a = getattr(plan, c)
        if a.shape != plan.time.shape:
            raise PlanError(f'{c} has {a.size} samples, time has {n}')
    for c in ('time',) + CHANNELS:
        if not np.all(np.isfinite(getattr(plan, c))):
            raise PlanError(f'{c} contains NaN or inf')
    if abs(plan.time[0]) > 1e-9:
        raise PlanError(f'time must start at 0, starts at {plan.time[0]}')
    if np.any(np.diff(plan.time) <= 0):
        raise PlanError('time is not strictly increasing')
    fl = actuator.full_lift
    tol = lift_tol_frac * fl
    lift_from_angle = lift(actuator, plan.theta_m)
    if np.max(np.abs(lift_from_angle - plan.lift)) > tol:
        raise PlanError('lift is inconsistent with theta_m')
    if np.min(plan.lift) < -tol or np.max(plan.lift) > fl + tol:
        raise PlanError(f'lift leaves [0, {fl:.4g}] m')
    start, end = (0.0, fl) if plan.opening else (fl, 0.0)
    if abs(plan.lift[0] - start) > tol:
        raise PlanError(f'{plan.direction} plan must start at lift {start:.4g} m, starts at {plan.lift[0]:.4g}')
    if abs(plan.lift[-1] - end) > tol:
        raise PlanError(f'{plan.direction} plan must end at lift {end:.4g} m, ends at {plan.lift[-1]:.4g}')
    ipk = float(np.max(np.abs(plan.current)))
    if ipk > drive.current_limit * (1 + 1e-6):
        raise PlanError(f'peak current {ipk:.3g} A exceeds the limit {drive.current_limit:.3g} A')
    vpk = float(np.max(np.abs(plan.voltage)))
    if vpk > drive.bus_voltage * (1 + voltage_tol):
        raise PlanError(f'peak voltage {vpk:.3g} V exceeds the bus {drive.bus_voltage:.3g} V')
    if drive.unipolar:
        wrong = plan.current * drive.current_sign < -sign_tol
        if np.any(wrong):
            raise PlanError(f'{drive.topology} drive carries one current sign but the plan has '
                            f'{int(wrong.sum())} samples of the other')
    owed = float(np.max(np.abs(torque_left_over(actuator, plan.theta_m, plan.alpha_m, plan.current))))
    allowed = torque_tol_frac * actuator.Kc + abs(external_torque)
    if owed > allowed:
        raise PlanError(f'current disagrees with the motion: |J·α − T_c − k_f·I| reaches {owed:.3g} N·m, '
                        f'allowed {allowed:.3g} N·m')
    t595 = float(t_5_95(plan.time, plan.lift, fl, plan.opening))
    lim = limits.t_5_95(rpm)
    if not math.isfinite(t595) or t595 > lim * (1 + 1e-3):
        raise PlanError(f'5-95 % time {t595 * 1e3:.4g} ms exceeds {lim * 1e3:.4g} ms at {rpm:g} rpm')
    v_land = float(landing_velocity(actuator, plan.omega_m[-1]))
    if v_land > limits.landing_velocity_max * (1 + 1e-3):
        raise PlanError(f'landing velocity {v_land:.3g} m/s exceeds {limits.landing_velocity_max:.3g} m/s')
    if not math.isfinite(plan.ohmic_loss):
        plan.ohmic_loss = float(ohmic_loss(actuator, plan.time, plan.current))
    plan.t_5_95 = t595
    plan.landing_velocity = v_land
    return plan


def planned_external_torque(table: np.ndarray, p: ActuatorParams) -> np.ndarray | None:
    """J·α − T_c − k_f·I of a plan's own table rows; None below 1 % of Kc (a plan without one)."""
    th, alpha, cur = (table[:, COLUMN[c]] for c in ('theta_m', 'alpha_m', 'current'))
    ext = torque_left_over(p, th, alpha, cur)
    return ext if np.max(np.abs(ext)) > 1e-2 * p.Kc else None


class PlanStore:
    """Validated plans per (kind, direction), each kept for several speeds."""

    def __init__(self, actuator: ActuatorParams, drive: DriveParams, limits: ValveLimits, dt: float,
                 digest: str = '', open_ref_fraction=0.5, close_ref_fraction=0.5, max_per_key=12,
                 external_torque: dict | None = None):
        self.actuator, self.drive, self.limits = actuator, drive, limits
        self.dt = float(dt)
        self.digest = digest
        self.open_ref_fraction = open_ref_fraction
        self.close_ref_fraction = close_ref_fraction
        self.max_per_key = int(max_per_key)
        self.external_torque = dict(external_torque or {})   # (kind, direction) -> N·m a plan may count on
        self._plans: dict[tuple, list[Plan]] = {(k, d): [] for k in KINDS for d in DIRECTIONS}
        self.rejected = 0
        self.last_error = ''
        self.version = 0            # bumped on every change (callers cache selections on it)

    def add(self, plan: Plan) -> Plan:
        """Validate and keep a plan (replacing one of the same speed); raises PlanError."""
        try:
            self.prepare(plan)
        except PlanError as e:
            self.note_rejected(e)
            raise
        return self.insert(plan)

    def note_rejected(self, error: Exception):
        self.rejected += 1
        self.last_error = str(error)

    def prepare(self, plan: Plan) -> Plan:
        """Validate a plan and tabulate it at the control step (the costly part); raises PlanError.
        Reads only the store's fixed settings, so it may run on another thread than insert()."""
        validate_plan(plan, self.actuator, self.drive, self.limits, self.digest,
                      external_torque=self.external_torque.get(plan.key, 0.0))
        fl = self.actuator.full_lift
        frac = self.open_ref_fraction if plan.opening else self.close_ref_fraction
        lead = plan.time_to_lift(frac, fl)
        if plan.opening:
            plan.lead_open = lead
        else:
            plan.lead_close = lead
        plan.resample(self.dt)
        plan.ext_torque = planned_external_torque(plan.table, self.actuator)
        return plan

    def insert(self, plan: Plan) -> Plan:
        """Keep a prepared plan (replacing one of the same speed; cheap)."""
        lst = self._plans[plan.key]
        lst[:] = [p for p in lst if p.engine_speed_rpm != plan.engine_speed_rpm]
        lst.append(plan)
        lst.sort(key=lambda p: p.engine_speed_rpm)
        while len(lst) > self.max_per_key:   # evict the slowest, keep the fastest
            lst.pop(0)
        self.version += 1
        return plan

    def plans(self, kind, direction) -> list[Plan]:
        return list(self._plans[(kind, direction)])

    def provisional_count(self) -> int:
        """Provisional plans kept (each replaced by its speed's exact plan once that arrives)."""
        return sum(p.provisional for lst in self._plans.values() for p in lst)

    def covering(self, kind, direction, rpm) -> Plan | None:
        """The lowest-speed plan made for a speed >= rpm, or None."""
        for p in self._plans[(kind, direction)]:
            if p.engine_speed_rpm >= rpm:
                return p
        return None

    def for_close(self, kind, rpm) -> tuple[Plan | None, bool]:
        """(plan, covering): the covering close plan, else the fastest one (closing is safe)."""
        p = self.covering(kind, 'close', rpm)
        if p is not None:
            return p, True
        lst = self._plans[(kind, 'close')]
        return (lst[-1], False) if lst else (None, False)

    def can_open(self, kind, rpm) -> bool:
        return self.covering(kind, 'open', rpm) is not None and self.covering(kind, 'close', rpm) is not None

    def max_speed(self, kind, direction) -> float:
        lst = self._plans[(kind, direction)]
        return lst[-1].engine_speed_rpm if lst else 0.0


@dataclass
class _Request:
    rpm: float
    sent_at: float


class ReplanPolicy:
    """Which (kind, direction, rpm) plans to ask for, and when (no I/O here).

    - target speed: the latest valid engine-speed command (or the measured
      speed if higher).  The plan used at a speed is the covering one (the
      slowest made for a speed >= it), so a plan is wanted for the target
      unless that plan was made for a speed in [target, target + deadband]
      (deadband = max(deadband_rpm, deadband_frac·rpm), sized so such a plan
      costs < 1 % above the exact one: docs/nodes.md).  It is asked for at
      target + deadband/2, so it serves every speed within ±deadband/2 of the
      target (speed noise does not re-plan at every step);
    - if the plan used at the target is *provisional* (the planner's fallback
      while it polishes that speed), its speed is asked for again after a
      back-off (retry_min doubling to retry_max; ``provisional_rerequests``
      counts them) until the exact plan replaces it;
    - one request in flight per (kind, direction); a request without an answer
      within ``request_timeout`` (s) counts as failed;
    - after a failure, retry with exponential backoff (retry_min .. retry_max s);
    - ``prefetch_rpm`` speeds are requested once at start, so a covering plan
      for the top of the range exists early.
    ``now`` is any monotonic clock in seconds, supplied by the caller.
    """

    def __init__(self, store: PlanStore, deadband_rpm=default('plans.deadband_rpm'),
                 deadband_frac=default('plans.deadband_frac'), request_timeout=5.0,
                 retry_min=0.5, retry_max=8.0, prefetch_rpm=(6000.0,), kinds=KINDS):
        self.store = store
        self.deadband_rpm, self.deadband_frac = float(deadband_rpm), float(deadband_frac)
        self.request_timeout = float(request_timeout)
        self.retry_min, self.retry_max = float(retry_min), float(retry_max)
        self.keys = [(k, d) for k in kinds for d in DIRECTIONS]
        self.inflight: dict[tuple, _Request] = {}
        self.backoff = {k: 0.0 for k in self.keys}
        self.retry_at = {k: -math.inf for k in self.keys}
        self.failures = 0
        self.provisional_backoff = {k: 0.0 for k in self.keys}
        self.provisional_retry_at = {k: -math.inf for k in self.keys}
        self.provisional_rerequests = 0
        self.prefetch = [float(r) for r in prefetch_rpm]
        self._prefetched: set = set()
        self.target_rpm = None

    def deadband(self, rpm):
        return max(self.deadband_rpm, self.deadband_frac * rpm)

    def set_target(self, rpm):
        self.target_rpm = float(rpm)

    def _used(self, key, rpm):
        """The plan the store would use at rpm if it is close enough (made for [rpm, rpm + deadband])."""
        p = self.store.covering(*key, rpm)
        return p if p is not None and p.engine_speed_rpm <= rpm + self.deadband(rpm) else None

    def _have(self, key, rpm):
        return self._used(key, rpm) is not None

    def request_speed(self, rpm):
        """The speed to plan for when the target is rpm: covers it, with half the deadband to spare."""
        return rpm + 0.5 * self.deadband(rpm)

    def due(self, now, available=True) -> list[tuple[str, str, float]]:
        """Requests to send now: (kind, direction, rpm).  Marks them in flight."""
        out = []
        for key, req in list(self.inflight.items()):
            if now - req.sent_at > self.request_timeout:
                self.failed(key, now)
        if not available:
            return out
        for key in self.keys:
            if key in self.inflight or now < self.retry_at[key]:
                continue
            want = None
            used = self._used(key, self.target_rpm) if self.target_rpm is not None else None
            if self.target_rpm is not None and used is None:
                want = self.request_speed(self.target_rpm)      # the commanded speed first
            elif used is not None and used.provisional:
                if now >= self.provisional_retry_at[key]:      # its exact plan, once polished
                    want = used.engine_speed_rpm
                    self.provisional_rerequests += 1
            else:
                for r in self.prefetch:
                    if (key, r) not in self._prefetched:
                        if self._have(key, r):
                            self._prefetched.add((key, r))
                        else:
                            want = r
                            break
            if want is not None:
                self.inflight[key] = _Request(want, now)
                out.append((key[0], key[1], want))
        return out

    def answered(self, kind, direction, rpm, ok: bool, now, provisional: bool = False):
        key = (kind, direction)
        req = self.inflight.pop(key, None)
        if req is not None and req.rpm in self.prefetch:
            self._prefetched.add((key, req.rpm))   # a prefetch is tried once per answer
        if ok:
            self.backoff[key] = 0.0
            self.retry_at[key] = -math.inf
            b = self.provisional_backoff[key] if provisional else 0.0
            b = (self.retry_min if b <= 0 else min(2 * b, self.retry_max)) if provisional else 0.0
            self.provisional_backoff[key] = b
            self.provisional_retry_at[key] = now + b if provisional else -math.inf
        else:
            self.failed(key, now, popped=True)

    def failed(self, key, now, popped=False):
        if not popped:
            self.inflight.pop(key, None)
        self.failures += 1
        b = self.backoff[key]
        b = self.retry_min if b <= 0 else min(2 * b, self.retry_max)
        self.backoff[key] = b
        self.retry_at[key] = now + b
