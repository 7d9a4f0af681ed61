"""θm ↔ θe ↔ lift.  Lift is linear in θm (constant J_eq, eq. 1), zero at the seat."""
import numpy as np

from .jit import jitable
from .params import ActuatorParams


@jitable
def lift_of(theta_m, r, theta_seat):
    """lift = r·(θm − θm,seat), m (the compiled kernels' form of :func:`lift`)."""
    return r * (theta_m - theta_seat)


def theta_e(p: ActuatorParams, theta_m):
    """Electrical angle, rad: θe = (poles/2)·θm."""
    return p.pole_pairs * np.asarray(theta_m, dtype=float)


def theta_m_from_e(p: ActuatorParams, theta_e_):
    return np.asarray(theta_e_, dtype=float) / p.pole_pairs


def lift(p: ActuatorParams, theta_m):
    """Valve lift, m, from the seat."""
    return lift_of(np.asarray(theta_m, dtype=float), p.r, p.theta_m_seat)


def theta_m_from_lift(p: ActuatorParams, x):
    return p.theta_m_seat + np.asarray(x, dtype=float) / p.r


def valve_velocity(p: ActuatorParams, omega_m):
    """Linear valve velocity, m/s."""
    return p.r * np.asarray(omega_m, dtype=float)
