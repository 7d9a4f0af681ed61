"""The valve transition in the phase plane, written once for numpy and for numba.

θ is the independent variable; on a fixed grid of angles θ_0 … θ_n (signed steps Δθ):

    W(θ)   = ∫ k_f·I dθ                        electrical work (trapezoid)
    ω(θ)²  = (2/J_eq)·(U(θ0) − U(θ) + W(θ) + W_ext(θ))
    dt     = 2|Δθ|/(ω_i + ω_{i+1})              exact where ω² is linear in θ over a step
    E      = Σ R·(I_i² + I_{i+1}²)/2 · dt       ohmic loss (ctamd_model.energy.ohmic_increment)
    V      = R·I + k_f·θ̇ + L·(dI/dθ)·θ̇         (ctamd_model.equations.coil_voltage)

Every function is :func:`~ctamd_model.jit.jitable` and uses only what numba
compiles for 1-D float arrays: ctamd_planner's PhaseGrid calls them with numpy
(its reference, verification and plan metrics), and its Nelder–Mead objective
is one numba kernel calling the same lines.  Division by a zero speed gives
+inf (a stall) in both faces: numpy code calls them under ``np.errstate``.

``G`` is the grid's float pack of indices and limits, laid out by the ``G_*``
indices below and filled by the planner (PhaseGrid.pack).
"""
from __future__ import annotations

import numpy as np

from .energy import ohmic_increment
from .equations import coil_voltage
from .jit import jitable

# -- the grid pack ----------------------------------------------------------------
(G_D, G_I5, G_I95, G_IFAR, G_T595, G_TOTAL, G_VLAND, G_IMAX, G_ISTART, G_VLO, G_VHI, G_VBUS, G_VHUMP,
 G_R_ARM, G_SIGN, G_UNIPOLAR, G_INV_J2, G_GAS, G_INV_TAU, G_J, G_L, G_RES) = range(22)
G_SIZE = 22

# normalised constraint excesses (<= 0 satisfied), in this order
VIOLATIONS = ('t_5_95', 'total_time', 'landing_velocity', 'current_limit', 'start_current', 'bus_voltage',
              'hump_velocity', 'landing_current', 'current_sign')


@jitable
def cumwork(torque, dth):
    """∫ torque dθ from the start along the (signed) path, trapezoid; 1-D."""
    w = np.zeros(torque.shape[0])
    w[1:] = np.cumsum(0.5 * (torque[1:] + torque[:-1]) * dth)
    return w


@jitable
def omega2(U, w, w_ext, G):
    """ω² along the path from the energy balance (J_eq·ω²/2 = U0 − U + W + W_ext)."""
    return G[G_INV_J2] * (U[0] - U + w + w_ext)


@jitable
def times(omega, dth):
    """(t from the start, dt per interval); dt = +inf where both ends stand still."""
    dt = 2.0 * np.abs(dth) / (omega[1:] + omega[:-1])
    t = np.zeros(omega.shape[0])
    t[1:] = np.cumsum(dt)
    return t, dt


@jitable
def gas_torque(t, G):
    """The exhaust gas force's torque along +θ at the times t (opposing opening; 0 without gas)."""
    return -G[G_GAS] * np.exp(-t * G[G_INV_TAU])


@jitable
def motion(current, ext, kf, U, dth, G):
    """(ω², |ω|, t, dt) for a current and an external torque on the grid."""
    w = cumwork(kf * current, dth)
    if G[G_GAS] > 0.0:
        om2 = omega2(U, w, cumwork(ext, dth), G)
    else:                       # no external torque: skip its (zero) work
        om2 = omega2(U, w, 0.0, G)
    omega = np.sqrt(np.maximum(om2, 0.0))
    t, dt = times(omega, dth)
    return om2, omega, t, dt


@jitable
def loss(current, dt, G):
    """Ohmic loss of the path, J (+inf for a stalled one)."""
    return np.sum(ohmic_increment(G[G_RES], dt, current[:-1], current[1:]))


@jitable
def voltages(current, thdot, slope, kf, G, P):
    """(base, v_r, v_l): R·I + k_f·θ̇ at the nodes, and with the one-sided L·(dI/dθ)·θ̇ of the
    piecewise-linear current (``slope`` per interval) at the intervals' starts (v_r) and ends
    (v_l).  Plain arithmetic and slices: it takes CasADi symbols too (the collocation)."""
    base = coil_voltage(kf, thdot, current, 0.0, P)
    return base, base[:-1] + G[G_L] * slope * thdot[:-1], base[1:] + G[G_L] * slope * thdot[1:]


@jitable
def violations(current, omega, t, v_r, v_l, G):
    """The normalised excesses, in the order of :data:`VIOLATIONS` (the last one only counts for a
    one-sign drive: it is 0 otherwise)."""
    out = np.zeros(9)
    i5, i95, ifar = int(G[G_I5]), int(G[G_I95]), int(G[G_IFAR])
    out[0] = (t[i95] - t[i5]) * G[G_D] / G[G_T595] - 1.0
    out[1] = t[t.shape[0] - 1] / G[G_TOTAL] - 1.0
    out[2] = G[G_R_ARM] * omega[omega.shape[0] - 1] / G[G_VLAND] - 1.0
    out[3] = np.max(np.abs(current)) / G[G_IMAX] - 1.0
    out[4] = abs(current[0]) / G[G_ISTART] - 1.0
    vmax = max(np.max(v_r), np.max(v_l))
    vmin = min(np.min(v_r), np.min(v_l))
    out[5] = max(vmax - G[G_VHI], G[G_VLO] - vmin) / G[G_VBUS]
    out[6] = 1.0 - G[G_R_ARM] * omega[ifar] / G[G_VHUMP]
    out[7] = abs(current[current.shape[0] - 1]) / G[G_IMAX]
    if G[G_UNIPOLAR] != 0.0:
        out[8] = np.max(-G[G_SIGN] * current) / G[G_IMAX]
    return out
