"""Metrics of a valve transition: 5–95 % time, landing velocity, energies, limits.

Batch functions take samples with time along axis 0 and return one value per
trailing index (valve).  :class:`TransitionRecorder` computes the same metrics
step by step, for a control loop that sees one sample at a time.  Both use the
one crossing rule, :func:`crossing`.

Current sign: +1 or −1 when every sample above ``sign_tol`` amperes has that
sign, 0 when there is no current, 2 (:data:`BIPOLAR`) when both signs occur.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .energy import ohmic_increment, ohmic_loss, supply_energy, supply_increment
from .jit import vectorize
from .kinematics import lift, valve_velocity
from .params import ActuatorParams, DriveParams, TransitionLimits

BIPOLAR = 2
#: the 5–95 % time runs between these fractions of full lift
LIFT_LEVELS = (0.05, 0.95)


def lift_levels(full_lift: float, opening: bool) -> tuple[float, float]:
    """The two lift levels in the order a transition crosses them, m."""
    lo, hi = LIFT_LEVELS[0] * full_lift, LIFT_LEVELS[1] * full_lift
    return (lo, hi) if opening else (hi, lo)


def crossing(y0, y1, level, t0, t1, rising):
    """When y passes ``level`` between two samples (linear), NaN if it does not.

    Directed: rising needs y0 < level ≤ y1, falling y0 > level ≥ y1."""
    if (y0 < level <= y1) if rising else (y0 > level >= y1):
        frac = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
        return t0 + frac * (t1 - t0)
    return math.nan


#: :func:`crossing` over arrays (one ufunc from the same scalar definition)
crossings = vectorize('float64(float64, float64, float64, float64, float64, boolean)')(crossing)


def _first(c):
    """First non-NaN entry along axis 0 (NaN if none) and its index (len if none)."""
    ok = ~np.isnan(c)
    k = np.where(ok.any(axis=0), np.argmax(ok, axis=0), c.shape[0])
    val = np.take_along_axis(np.concatenate([c, np.full((1,) + c.shape[1:], np.nan)]), k[None], 0)[0]
    return val, k


def t_5_95(t, lift_, full_lift, opening=True):
    """Time from the first 5 % crossing to the first 95 % crossing after it (95 % → 5 % closing), s."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(lift_, dtype=float)
    cols = y.reshape(y.shape[0], -1)
    first, second = lift_levels(full_lift, opening)
    t0, t1 = t[:-1, None], t[1:, None]
    c1 = crossings(cols[:-1], cols[1:], first, t0, t1, bool(opening))
    c2 = crossings(cols[:-1], cols[1:], second, t0, t1, bool(opening))
    ta, ka = _first(c1)
    c2 = np.where(np.arange(c2.shape[0])[:, None] >= ka[None], c2, np.nan)
    tb, _ = _first(c2)
    return (tb - ta).reshape(y.shape[1:])


def landing_velocity(p: ActuatorParams, omega_m):
    """|valve velocity| at the contact, m/s."""
    return np.abs(valve_velocity(p, omega_m))


def current_sign(current, sign_tol=0.05):
    current = np.asarray(current, dtype=float)
    pos = np.any(current > sign_tol, axis=0)
    neg = np.any(current < -sign_tol, axis=0)
    return np.where(pos & neg, BIPOLAR, np.where(pos, 1, np.where(neg, -1, 0)))


@dataclass(frozen=True)
class TransitionMetrics:
    """One transition's metrics (arrays, one entry per valve, from the batch function)."""
    t_5_95: float                  # s
    duration: float                # s, first to last sample
    landing_velocity: float        # m/s, |valve velocity| at the landing
    ohmic_loss: float              # J, ∫R·I² dt
    supply_energy: float           # J, from the bus, by topology
    peak_current: float = math.nan  # A, max |I|
    peak_voltage: float = math.nan  # V, max |V|
    current_sign: int = 0          # +1, −1, 0 or 2 (bipolar)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def check_limits(m: TransitionMetrics, limits: TransitionLimits, slack: float) -> dict:
    """{name: relative excess} of every limited metric above limit·(1 + slack); empty = within.

    A NaN metric or limit counts as a violation (excess NaN): not measured is not met.  An
    infinite limit is no limit."""
    out = {}
    for name in ('t_5_95', 'duration', 'landing_velocity'):
        v, lim = float(getattr(m, name)), float(getattr(limits, name))
        if lim == math.inf:
            continue
        if not (math.isfinite(v) and v <= lim * (1.0 + slack)):
            out[name] = v / lim - 1.0 if math.isfinite(v) and lim > 0 else math.nan
    return out


def transition_metrics(p: ActuatorParams, drive: DriveParams, t, theta_m, omega_m, current, voltage,
                       opening=True, held=False, precharged=False) -> TransitionMetrics:
    """All metrics of a sampled seat→stop (or stop→seat) transition.

    held: the voltage samples are held over the step ending at them (see supply_energy);
    precharged: the coil holds I[0] at the start, charged from the bus while the contact held
    the valve, so its ½·L·I₀² is drawn too (its ramp's R·I² is not counted, as in the ohmic loss)."""
    t = np.asarray(t, dtype=float)
    current = np.asarray(current, dtype=float)
    voltage = np.asarray(voltage, dtype=float)
    supply = supply_energy(drive, t, voltage, current, held)
    if precharged:
        supply = supply + 0.5 * p.L * current[0] ** 2
    return TransitionMetrics(
        t_5_95=t_5_95(t, lift(p, theta_m), p.full_lift, opening),
        duration=t[-1] - t[0],
        landing_velocity=landing_velocity(p, np.asarray(omega_m, dtype=float)[-1]),
        ohmic_loss=ohmic_loss(p, t, current),
        supply_energy=supply,
        peak_current=np.max(np.abs(current), axis=0),
        peak_voltage=np.max(np.abs(voltage), axis=0),
        current_sign=current_sign(current),
    )


class TransitionRecorder:
    """The metrics of transitions measured one control step at a time, vectorised over valves.

    Samples: lift, current and the voltage held over the step that ends at each sample.
    Each valve has at most one open transition; :meth:`finish` returns its TransitionMetrics
    (peak current/voltage and current sign are not tracked: NaN, 0)."""

    def __init__(self, n: int, R: float, full_lift: float, drive: DriveParams):
        self.n, self.R, self.full_lift, self.drive = int(n), float(R), float(full_lift), drive
        self.active = np.zeros(n, dtype=bool)
        self.opening = np.zeros(n, dtype=bool)
        self.ohmic = np.zeros(n)
        self.supply = np.zeros(n)
        self.t_first = np.full(n, np.nan)     # first crossing of the first level
        self.t_second = np.full(n, np.nan)    # first crossing of the second level after it
        self.t_start = np.zeros(n)
        self.prev_lift = np.zeros(n)
        self.prev_t = np.zeros(n)
        self.prev_i = np.zeros(n)

    def start(self, i: int, t: float, lift_: float, current: float, opening: bool):
        self.active[i] = True
        self.opening[i] = opening
        self.ohmic[i] = self.supply[i] = 0.0
        self.t_first[i] = self.t_second[i] = np.nan
        self.t_start[i] = t
        self.prev_lift[i], self.prev_t[i], self.prev_i[i] = lift_, t, current

    def update(self, t, lift_, current, voltage):
        """One sample for every valve (finite arrays); returns the active valves' indices."""
        idx = np.flatnonzero(self.active)
        if idx.size == 0:
            return idx
        y1, y0 = lift_[idx], self.prev_lift[idx]
        i1, i0 = current[idx], self.prev_i[idx]
        t0 = self.prev_t[idx]
        h = t - t0
        self.ohmic[idx] += ohmic_increment(self.R, h, i0, i1)
        self.supply[idx] += supply_increment(self.drive, h, voltage[idx], i0, i1)
        op = self.opening[idx]
        for k, i in enumerate(idx.tolist()):
            first, second = lift_levels(self.full_lift, op[k])
            if self.t_first[i] != self.t_first[i]:          # NaN: the first level not crossed yet
                self.t_first[i] = crossing(y0[k], y1[k], first, t0[k], t, op[k])
            if self.t_first[i] == self.t_first[i] and self.t_second[i] != self.t_second[i]:
                self.t_second[i] = crossing(y0[k], y1[k], second, t0[k], t, op[k])
        self.prev_lift[idx] = y1
        self.prev_i[idx] = i1
        self.prev_t[idx] = t
        return idx

    def finish(self, i: int, t: float, landing_velocity_: float) -> TransitionMetrics:
        self.active[i] = False
        return TransitionMetrics(t_5_95=float(self.t_second[i] - self.t_first[i]),
                                 duration=float(t - self.t_start[i]), landing_velocity=float(landing_velocity_),
                                 ohmic_loss=float(self.ohmic[i]), supply_energy=float(self.supply[i]))
