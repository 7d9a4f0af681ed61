"""The actuator model's torque maps with cached constants (hot path of the control loop).

For the default sinusoidal shapes (cogging order 2, electrical order 1) one
sin and one cos serve both maps; any other shape falls back to ctamd_model.
"""
from __future__ import annotations

import numpy as np

from ctamd_model import ActuatorParams


class FastModel:
    def __init__(self, p: ActuatorParams):
        self.p = p
        self.pp = float(p.pole_pairs)
        cs, es = p.cogging_shape, p.electrical_shape
        self.fast = cs.kind == 'sinusoidal' and es.kind == 'sinusoidal' and cs.order == 2 and es.order == 1
        self.kc2 = 2.0 * p.Kc * float(cs.sign)
        self.kt = p.Kt * float(es.sign)
        self.Kt, self.Kc, self.R, self.L, self.J = p.Kt, p.Kc, p.R, p.L, p.J_eq
        self.r = p.r
        self.seat, self.stop = p.theta_m_seat, p.theta_m_stop
        self.full_lift = p.full_lift

    def maps(self, theta_m):
        """(k_f = Kt·f_e, T_c) at θm."""
        x = self.pp * theta_m
        if self.fast:
            s = np.sin(x)
            return self.kt * s, self.kc2 * s * np.cos(x)
        p = self.p
        return p.Kt * p.electrical_shape(x), p.Kc * p.cogging_shape(x)

    def kf(self, theta_m):
        if self.fast:
            return self.kt * np.sin(self.pp * theta_m)
        return self.p.Kt * self.p.electrical_shape(self.pp * theta_m)

    def lift(self, theta_m):
        return self.r * (theta_m - self.seat)


def finite_or(x, fill=0.0):
    """x with NaN/inf replaced by ``fill`` (cheap when all finite)."""
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    if ok.all():
        return x
    return np.where(ok, x, fill)
