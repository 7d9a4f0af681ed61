"""The actuator model's torque maps and constants for the control loop (hot path).

A face of ctamd_model: the maps are ctamd_model.TorqueMaps (the sinusoid fast
path — one sin and one cos for both maps — or the shapes of any other model),
the equations' parameter pack is ``P``, lift is ctamd_model's.
"""
from __future__ import annotations

import numpy as np

from ctamd_model import ActuatorParams, TorqueMaps
from ctamd_model.kinematics import lift_of


class FastModel:
    def __init__(self, p: ActuatorParams):
        self.p = p
        self.torque_maps = TorqueMaps(p)
        self.Pv = self.torque_maps.Pv          # the equations' parameter pack (floats)
        self.fast = self.torque_maps.fast
        self.Kt, self.Kc, self.R, self.L, self.J = p.Kt, p.Kc, p.R, p.L, p.J_eq
        self.r = p.r
        self.seat, self.stop = p.theta_m_seat, p.theta_m_stop
        self.full_lift = p.full_lift

    def maps(self, theta_m):
        """(k_f = Kt·f_e, T_c) at θm."""
        return self.torque_maps(theta_m)

    def kf(self, theta_m):
        return self.torque_maps.kf(theta_m)

    def lift(self, theta_m):
        return lift_of(theta_m, self.r, self.seat)


def finite_or(x, fill=0.0):
    """x with NaN/inf replaced by ``fill`` (cheap when all finite)."""
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    if ok.all():
        return x
    return np.where(ok, x, fill)
