"""Energy and lift metrics of sampled transitions (time along axis 0).

Vectorised over trailing axes (valves): each metric returns one value per
valve.  Current sign: +1 or −1 when every sample above ``sign_tol`` amperes has
that sign, 0 when there is no current, 2 when both signs occur (bipolar).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import trapezoid

from .params import ActuatorParams

BIPOLAR = 2


def ohmic_loss(p: ActuatorParams, t, current):
    """E = ∫R·I² dt, J."""
    return trapezoid(p.R * np.asarray(current, dtype=float) ** 2, np.asarray(t, dtype=float), axis=0)


def supply_energy(t, voltage, current):
    """∫V·I dt at the coil terminals, J (negative parts are energy returned)."""
    return trapezoid(np.asarray(voltage) * np.asarray(current), np.asarray(t, dtype=float), axis=0)


def current_sign(current, sign_tol=0.05):
    current = np.asarray(current, dtype=float)
    pos = np.any(current > sign_tol, axis=0)
    neg = np.any(current < -sign_tol, axis=0)
    return np.where(pos & neg, BIPOLAR, np.where(pos, 1, np.where(neg, -1, 0)))


def crossing_time(t, y, level):
    """First time y crosses ``level`` (linear interpolation), NaN if never. 1-D."""
    y = np.asarray(y, dtype=float)
    s = np.sign(y - level)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    if s[0] == 0:
        return float(t[0])
    if idx.size == 0:
        return float('nan')
    i = idx[0]
    if y[i + 1] == y[i]:
        return float(t[i])
    return float(t[i] + (level - y[i]) * (t[i + 1] - t[i]) / (y[i + 1] - y[i]))


def t_5_95(t, lift, full_lift, opening=True):
    """Time between 5 % and 95 % of ``full_lift`` (opening) or 95 % → 5 % (closing), s."""
    lift = np.asarray(lift, dtype=float)
    cols = lift.reshape(lift.shape[0], -1)
    lo, hi = 0.05 * full_lift, 0.95 * full_lift
    out = []
    for c in cols.T:
        a, b = (lo, hi) if opening else (hi, lo)
        out.append(crossing_time(t, c, b) - crossing_time(t, c, a))
    return np.array(out).reshape(lift.shape[1:])


@dataclass
class TransitionMetrics:
    t_5_95: np.ndarray             # s
    duration: np.ndarray           # s, first to last sample
    landing_velocity: np.ndarray   # m/s, |valve velocity| at the last sample
    ohmic_loss: np.ndarray         # J
    supply_energy: np.ndarray      # J
    peak_current: np.ndarray       # A, max |I|
    peak_voltage: np.ndarray       # V, max |V|
    current_sign: np.ndarray       # +1, −1, 0 or 2 (bipolar)


def transition_metrics(p: ActuatorParams, t, theta_m, omega_m, current, voltage, opening=True):
    """All metrics of a sampled seat→stop (or stop→seat) transition."""
    from .kinematics import lift
    t = np.asarray(t, dtype=float)
    x = lift(p, theta_m)
    omega_m = np.asarray(omega_m, dtype=float)
    return TransitionMetrics(
        t_5_95=t_5_95(t, x, p.full_lift, opening),
        duration=np.asarray(t[-1] - t[0]),
        landing_velocity=np.abs(p.r * omega_m[-1]),
        ohmic_loss=ohmic_loss(p, t, current),
        supply_energy=supply_energy(t, voltage, current),
        peak_current=np.max(np.abs(current), axis=0),
        peak_voltage=np.max(np.abs(voltage), axis=0),
        current_sign=current_sign(current),
    )
