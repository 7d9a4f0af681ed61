"""The actuator's equations, written once for numpy arrays and for compiled scalars.

    J_eq·θ̈m = T_c(θe) + k_f(θe)·I + T_d        k_f = Kt·f_e(θe): torque per ampere = back-EMF per rad/s
    L·dI/dt  = V − R·I − k_f(θe)·θ̇m

T_d is whatever the parameter pack ``P`` holds of friction (viscous, smoothed
Coulomb) and the exhaust gas force, plus an optional external torque.  Each
function is :func:`~ctamd_model.jit.jitable`: numpy code calls it with arrays
(one valve per element), a numba kernel gets it compiled for scalars.  The
arithmetic order is part of the definition — the sim's two backends and the
driver agree bit for bit because they run these lines.

``P`` is a float array, laid out by the ``P_*`` indices and filled by :func:`pack`.

Torque maps: the default shapes (cogging −Kc·sin 2θe, electrical Kt·sin θe)
take the *sinusoid fast path*, one sin and one cos for both maps
(T_c = 2·Kc·sign·sinθe·cosθe), which compiles.  Any other shape (a measured
table) is evaluated by its TorqueShape (a scipy spline): pass ``maps`` — a
numpy-only fallback, documented in :class:`ctamd_model.TorqueMaps`.
"""
from __future__ import annotations

import math

import numpy as np

from .jit import jitable, numba, where
from .params import ActuatorParams

if numba is not None:
    from numba.extending import overload

# -- the parameter pack ---------------------------------------------------------
(P_PP, P_KT, P_KC2, P_R, P_INV_L, P_INV_J, P_VISC, P_COUL, P_INV_WS, P_GAS, P_INV_TAU, P_L) = range(12)
P_SIZE = 12


def pack(p: ActuatorParams, mismatch: dict | None = None, *, viscous: float = 0.0, coulomb: float = 0.0,
         coulomb_smoothing: float = 0.5, gas_force_peak: float = 0.0, gas_decay: float = 3e-4) -> np.ndarray:
    """The float array the equations read, for ``p`` (times any ``mismatch`` factors, e.g.
    {'Kc': 0.9, 'J': 1.1}; 'J' scales the valve mass too) and the plant's friction and gas force.

    viscous: N·m·s/rad; coulomb: N·m, smoothed as tanh(ω/coulomb_smoothing); gas_force_peak: N
    at the valve (torque F·r), decaying with gas_decay (s)."""
    if mismatch:
        m = dict(mismatch)
        if 'J' in m:
            m['m'] = m['J']
        p = p.scaled(**m)
    P = np.zeros(P_SIZE)
    P[P_PP] = float(p.pole_pairs)
    P[P_KT] = p.Kt * float(p.electrical_shape.sign)
    P[P_KC2] = 2.0 * p.Kc * float(p.cogging_shape.sign)      # Kc·sign·sin 2x = KC2·sin x·cos x
    P[P_R] = p.R
    P[P_INV_L] = 1.0 / p.L
    P[P_INV_J] = 1.0 / p.J_eq
    P[P_VISC] = float(viscous)
    P[P_COUL] = float(coulomb)
    P[P_INV_WS] = 1.0 / float(coulomb_smoothing)
    P[P_GAS] = float(gas_force_peak) * p.r
    P[P_INV_TAU] = 1.0 / float(gas_decay)
    P[P_L] = p.L
    return P


def fast_path(p: ActuatorParams) -> bool:
    """True when both shapes are the default sinusoids (cogging order 2, electrical order 1)."""
    cs, es = p.cogging_shape, p.electrical_shape
    return cs.kind == 'sinusoidal' and es.kind == 'sinusoidal' and cs.order == 2 and es.order == 1


# -- torque maps (sinusoid fast path) ----------------------------------------------
@jitable
def torque_maps(th, P):
    """(k_f, T_c) at θm: one sin and one cos serve both maps."""
    x = P[P_PP] * th
    s = np.sin(x)
    return P[P_KT] * s, P[P_KC2] * s * np.cos(x)


@jitable
def torque_factor_fast(th, P):
    """k_f alone (the back-EMF constant at θm)."""
    return P[P_KT] * np.sin(P[P_PP] * th)


def gas_active(g0):
    """Whether the gas term is evaluated: numpy code evaluates every valve (−inf gives 0);
    compiled code skips a valve with g0 = −inf (the overload below), the same result."""
    return True


if numba is not None:
    @overload(gas_active, inline='always')
    def _gas_active_scalar(g0):
        return lambda g0: g0 != -math.inf


# -- the right-hand side -----------------------------------------------------------
@jitable
def acceleration(k, tc, om, I, t, g0, td, P):
    """θ̈m = (T_c + k_f·I + T_d)/J_eq, T_d = td − friction(ω) − gas(t).

    g0: blow-down start per valve (−inf: none; +inf: the closed valve held by the full force on
    its seat, see ctamd_sim); None skips the gas term altogether.  td: an external torque or None."""
    tq = tc + k * I
    if td is not None:
        tq = tq + td
    if P[P_VISC] != 0.0:
        tq = tq - P[P_VISC] * om
    if P[P_COUL] != 0.0:
        tq = tq - P[P_COUL] * np.tanh(om * P[P_INV_WS])
    if g0 is not None:
        if gas_active(g0):
            tq = tq - P[P_GAS] * np.exp(np.minimum(g0 - t, 0.0) * P[P_INV_TAU])
    return tq * P[P_INV_J]


@jitable
def current_rate(k, om, I, V, sg, cd, P):
    """dI/dt = (V − R·I − k_f·ω)/L.

    sg: a one-sign drive's carried sign s (0: either sign) — where I is exactly 0 and dI/dt
    would take the wrong sign the diodes block and the coil floats (dI/dt = 0); a stage value
    past zero is the smooth continuation, the caller locates that crossing.  cd: 0 for an
    open coil (no current can change), 1 otherwise.  None: no such constraint anywhere."""
    di = (V - P[P_R] * I - k * om) * P[P_INV_L]
    if sg is not None:
        di = where((I == 0.0) & (sg * di < 0.0), 0.0, di)
    if cd is not None:
        di = di * cd
    return di


@jitable
def coil_voltage(k, om, I, v_ind, P):
    """The coil equation solved for the voltage: V = R·I + k_f·ω + v_ind, v_ind = L·dI/dt
    (the caller forms it: from a slope along a path, or a one-step change ΔI/dt)."""
    return P[P_R] * I + k * om + v_ind


@jitable
def rhs(th, om, I, V, t, g0, sg, cd, td, P, maps):
    """(θ̈m, dI/dt) at one state; ``maps`` (numpy only) evaluates non-default torque shapes."""
    if maps is None:
        k, tc = torque_maps(th, P)
    else:
        k, tc = maps(th)
    return acceleration(k, tc, om, I, t, g0, td, P), current_rate(k, om, I, V, sg, cd, P)


# -- the integration sub-step ------------------------------------------------------
@jitable(inline=True)
def rk4_substep(th, om, I, V, t, h, fr, sg, cd, g0, P, maps, a1, d1):
    """One classic RK4 step of length h with V held: (θ, ω, I, ∫I dt, ∫I² dt).

    fr: 1 for a free valve, 0 for one a contact holds or that is stuck (its acceleration is
    masked, θ and ω stay).  a1, d1: the unmasked derivative at the start, ``rhs`` there (the
    callers have it: a latched valve's release check needs it too).  q = ∫I dt and w = ∫I² dt
    use the same weights: the ohmic loss is R·w and a supply that draws c watts per ampere
    gives c·q.  The current is returned unprojected: a one-sign caller clips a wrong-sign
    result (and locates the zero crossing)."""
    hh = 0.5 * h
    a1 = a1 * fr
    om2 = om + hh * a1
    I2 = I + hh * d1
    a2, d2 = rhs(th + hh * om, om2, I2, V, t + hh, g0, sg, cd, None, P, maps)
    a2 = a2 * fr
    om3 = om + hh * a2
    I3 = I + hh * d2
    a3, d3 = rhs(th + hh * om2, om3, I3, V, t + hh, g0, sg, cd, None, P, maps)
    a3 = a3 * fr
    om4 = om + h * a3
    I4 = I + h * d3
    a4, d4 = rhs(th + h * om3, om4, I4, V, t + h, g0, sg, cd, None, P, maps)
    a4 = a4 * fr
    h6 = h / 6.0
    thn = th + h6 * (om + 2.0 * (om2 + om3) + om4)
    omn = om + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    In = I + h6 * (d1 + 2.0 * (d2 + d3) + d4)
    q = h6 * (I + 2.0 * (I2 + I3) + I4)
    w = h6 * (I * I + 2.0 * (I2 * I2 + I3 * I3) + I4 * I4)
    return thn, omn, In, q, w



@jitable
def rk4_step(th, om, I, V, t, h, fr, sg, cd, g0, P, maps):
    """:func:`rk4_substep` from a state alone (the start derivative computed here)."""
    a1, d1 = rhs(th, om, I, V, t, g0, sg, cd, None, P, maps)
    return rk4_substep(th, om, I, V, t, h, fr, sg, cd, g0, P, maps, a1, d1)
