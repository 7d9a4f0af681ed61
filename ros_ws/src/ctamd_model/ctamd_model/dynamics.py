"""Torque maps, forward and inverse dynamics of the CTAMD, numpy face (docs/design.md §1.3–1.5).

    J_eq·θ̈m = T_c(θe) + Kt·I·f_e(θe) + T_d
    L·dI/dt  = V − R·I − Kt·f_e(θe)·θ̇m          (back-EMF)

with T_c = Kc·f_c(θe) (default f_c = −sin 2θe) and f_e default sin θe.  The
right-hand side itself is :mod:`ctamd_model.equations` (one definition for numpy
and compiled code); this module evaluates the shapes and serves arrays.
All functions broadcast over arrays (samples × valves).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import equations as eq
from .kinematics import theta_e
from .params import ActuatorParams


def cogging_torque(p: ActuatorParams, theta_m):
    """T_c, N·m (the valve 'spring'), from the cogging shape."""
    return p.Kc * p.cogging_shape(theta_e(p, theta_m))


def cogging_potential(p: ActuatorParams, theta_m):
    """U with dU/dθm = −T_c, J (zero-point arbitrary but fixed)."""
    return -p.Kc * p.cogging_shape.antiderivative(theta_e(p, theta_m)) / p.pole_pairs


def cogging_stiffness(p: ActuatorParams, theta_m):
    """k = −dT_c/dθm, N·m/rad (positive at the mid-stroke detent)."""
    return -p.Kc * p.pole_pairs * p.cogging_shape.derivative(theta_e(p, theta_m))


def torque_factor(p: ActuatorParams, theta_m):
    """Kt·f_e(θe): electrical torque per ampere and back-EMF per rad/s."""
    return p.Kt * p.electrical_shape(theta_e(p, theta_m))


def electrical_torque(p: ActuatorParams, theta_m, current):
    return torque_factor(p, theta_m) * np.asarray(current, dtype=float)


class TorqueMaps:
    """k_f(θm) and T_c(θm) of one actuator for hot loops, and its packed parameters ``P``.

    The default sinusoid shapes take the fast path (one sin and one cos, the same lines
    compiled kernels run: :func:`ctamd_model.equations.torque_maps`).  Any other shape —
    a measured table — is evaluated by its TorqueShape: ``shapes`` is then the callable to
    hand the equations as ``maps``.  Tables have no compiled form (scipy splines): code
    that compiles must check ``fast`` and fall back to numpy (ctamd_sim does).
    """

    def __init__(self, p: ActuatorParams, P: np.ndarray | None = None):
        self.p = p
        self.P = eq.pack(p) if P is None else P
        self.Pv = tuple(self.P.tolist())      # the same as floats: cheaper to index in numpy code
        self.fast = eq.fast_path(p)
        self.shapes = None if self.fast else self._shape_maps

    def _shape_maps(self, theta_m):
        x = self.Pv[eq.P_PP] * theta_m
        p = self.p
        return p.Kt * p.electrical_shape(x), p.Kc * p.cogging_shape(x)

    def __call__(self, theta_m):
        """(k_f, T_c) at θm."""
        if self.fast:
            return eq.torque_maps(theta_m, self.Pv)
        return self._shape_maps(theta_m)

    def kf(self, theta_m):
        """k_f alone."""
        if self.fast:
            return eq.torque_factor_fast(theta_m, self.Pv)
        return self.p.Kt * self.p.electrical_shape(self.Pv[eq.P_PP] * theta_m)


def external_torque(p: ActuatorParams, theta_m, alpha_m, current):
    """T_d = J_eq·θ̈m − T_c − k_f·I: the torque a motion and a current leave to outside forces
    (the equation of motion solved for its disturbance term; ≈ 0 for a plan made under the model)."""
    theta_m = np.asarray(theta_m, dtype=float)
    return (p.J_eq * np.asarray(alpha_m, dtype=float) - cogging_torque(p, theta_m)
            - torque_factor(p, theta_m) * np.asarray(current, dtype=float))


@functools.lru_cache(maxsize=32)
def torque_maps(p: ActuatorParams) -> TorqueMaps:
    """The (cached) TorqueMaps of an actuator."""
    return TorqueMaps(p)


def state_derivative(p: ActuatorParams, theta_m, omega_m, current, voltage, disturbance_torque=0.0):
    """d/dt of (θm, ωm, I) for the applied voltage and a disturbance torque (the equations' numpy face)."""
    m = torque_maps(p)
    th = np.asarray(theta_m, dtype=float)
    om = np.asarray(omega_m, dtype=float)
    alpha, didt = eq.rhs(th, om, current, voltage, 0.0, None, None, None, disturbance_torque, m.Pv, m.shapes)
    return om, alpha, didt


def magnetic_energy(p: ActuatorParams, current):
    """½·L·I², J."""
    return 0.5 * p.L * np.asarray(current, dtype=float) ** 2


def mechanical_energy(p: ActuatorParams, theta_m, omega_m):
    """Kinetic plus cogging potential energy, J (conserved by the unforced swing)."""
    return 0.5 * p.J_eq * np.asarray(omega_m) ** 2 + cogging_potential(p, theta_m)


# Below this |f_e| the motor has (almost) no torque: the inverse model is singular.
SINGULAR_BAND = np.sin(np.deg2rad(2.0))


@dataclass
class InverseResult:
    current: np.ndarray          # A
    voltage: np.ndarray          # V
    didt: np.ndarray             # A/s
    singular: np.ndarray         # bool mask of samples in the singular band
    singular_residual: float     # N·m, torque the motor would owe where f_e = 0 (must be ≈ 0)


def inverse_current(p: ActuatorParams, theta_m, alpha_m, disturbance_torque=0.0, band=SINGULAR_BAND):
    """I = (J_eq·θ̈m − T_c − T_d)/(Kt·f_e), with the mid-stroke singularity handled.

    Where |f_e(θe)| < ``band`` (about ±2° el round mid-stroke) the division is
    ill-posed: a finite current exists only if the numerator vanishes there
    (the cogging alone supplies J_eq·θ̈m).  Inside the band the current is
    bridged linearly between the nearest samples outside it (along the first
    axis, the time axis), and the numerator extrapolated to f_e = 0 is returned
    as ``residual`` (N·m): callers must reject a trajectory whose residual is
    not ~0, because no finite current can follow it.
    Returns (current, singular_mask, residual).
    """
    theta_m = np.asarray(theta_m, dtype=float)
    need = p.J_eq * np.asarray(alpha_m, dtype=float) - cogging_torque(p, theta_m) - disturbance_torque
    need = np.broadcast_to(need, np.broadcast_shapes(need.shape, theta_m.shape))
    fe = p.electrical_shape(theta_e(p, theta_m))
    fe = np.broadcast_to(fe, need.shape)
    singular = np.abs(fe) < band
    with np.errstate(divide='ignore', invalid='ignore'):
        current = np.where(singular, np.nan, need / (p.Kt * np.where(singular, 1.0, fe)))
    residual = _residual_at_zero(need, fe, singular)
    if singular.any():
        current = _bridge_nans(current)
    return current, singular, residual


def _residual_at_zero(need, fe, singular):
    """Torque owed where f_e = 0: intercept of a line fit need ≈ a + b·f_e in the band.

    A feasible trajectory has need ∝ f_e there (a ≈ 0); the intercept is the
    torque the motor cannot give, i.e. the trajectory's infinite-current defect.
    """
    worst = 0.0
    n2 = need.reshape(need.shape[0], -1)
    f2 = fe.reshape(fe.shape[0], -1)
    s2 = singular.reshape(singular.shape[0], -1)
    for j in range(n2.shape[1]):
        m = s2[:, j]
        if not m.any():
            continue
        if np.ptp(f2[m, j]) > 0:
            b, a = np.polyfit(f2[m, j], n2[m, j], 1)
        else:
            a = n2[m, j].mean()
        worst = max(worst, abs(float(a)))
    return worst


def _bridge_nans(a):
    """Linear interpolation over NaN runs along axis 0 (index as abscissa)."""
    a = np.array(a, dtype=float)
    flat = a.reshape(a.shape[0], -1)
    idx = np.arange(flat.shape[0])
    for j in range(flat.shape[1]):
        col = flat[:, j]
        bad = np.isnan(col)
        if bad.all():
            col[:] = 0.0
        elif bad.any():
            col[bad] = np.interp(idx[bad], idx[~bad], col[~bad])
    return flat.reshape(a.shape)


def inverse_dynamics(p: ActuatorParams, t, theta_m, omega_m, alpha_m, disturbance_torque=0.0,
                     band=SINGULAR_BAND) -> InverseResult:
    """Current and voltage a sampled trajectory needs (time along axis 0).

    V = R·I + Kt·f_e·θ̇m + L·dI/dt (the coil equation solved for V); dI/dt by second-order
    finite differences.
    """
    t = np.asarray(t, dtype=float)
    current, singular, residual = inverse_current(p, theta_m, alpha_m, disturbance_torque, band)
    didt = np.gradient(current, t, axis=0)
    voltage = eq.coil_voltage(torque_factor(p, theta_m), np.asarray(omega_m, dtype=float), current, p.L * didt,
                              torque_maps(p).Pv)
    return InverseResult(current, voltage, didt, singular, residual)
