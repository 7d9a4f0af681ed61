"""The unoptimised reference ("baseline"): the constant-torque BLDC energy-optimal
trajectory, i.e. min ∫θ̈² rest-to-rest, a cubic in time from contact to contact,
with its duration chosen so its 5–95 % time equals the limit at this speed.

It is evaluated through ctamd_model.inverse_dynamics; being odd-symmetric about
mid-stroke it puts θe = 0 and θ̈ = 0 at the same instant, so its singular
residual is ~0 and its current stays finite (it changes sign, and it steps at
t = 0 because the cubic starts with a finite acceleration).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ctamd_model import inverse_dynamics

from .phase_plane import Problem


def _tau(frac):
    return brentq(lambda u: 3 * u * u - 2 * u ** 3 - frac, 0.0, 1.0, xtol=1e-14)


def baseline_trajectory(prob: Problem, n: int = 4001):
    """(t, θ, ω, α, current, voltage, singular_residual) of the cubic baseline."""
    a = prob.suite.actuator
    th0, th1 = (a.theta_m_seat, a.theta_m_stop) if prob.direction == 'open' else (a.theta_m_stop, a.theta_m_seat)
    T = prob.t_5_95_limit / (_tau(0.95) - _tau(0.05))
    t = np.linspace(0.0, T, n)
    u = t / T
    dth = th1 - th0
    th = th0 + dth * (3 * u ** 2 - 2 * u ** 3)
    om = dth * (6 * u - 6 * u ** 2) / T
    al = dth * (6 - 12 * u) / T ** 2
    dist = 0.0
    if prob.gas_force_peak > 0:
        dist = -prob.gas_force_peak * np.exp(-t / prob.gas_force_decay) * a.r
    inv = inverse_dynamics(a, t, th, om, al, disturbance_torque=dist)
    return t, th, om, al, inv.current, inv.voltage, inv.singular_residual, T


def baseline_duration(prob: Problem) -> float:
    return prob.t_5_95_limit / (_tau(0.95) - _tau(0.05))


__all__ = ['baseline_trajectory', 'baseline_duration', 'math']
