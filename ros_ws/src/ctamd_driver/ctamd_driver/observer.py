"""Model-based state observer of every valve (vectorised, no rclpy).

Why: a 14-bit encoder quantises θm to 0.38 mrad (5 µm of lift); differencing
it at 20 kHz gives ±7.7 rad/s (±0.1 m/s) of velocity noise — a third of the
landing limit.  The observer instead predicts with the ctamd_model dynamics
and corrects with the encoder only through gains chosen for a bandwidth:

    states  x = (θ, ω, d)     d: lumped disturbance torque, N·m (gas force,
                               friction, Kc/Kt error — whatever the model misses)
    predict θ⁻ = θ + ω·dt + ½·a·dt²,  ω⁻ = ω + a·dt,  d⁻ = d
            a  = (T_c(θ_mid) + Kt·f_e(θ_mid)·Ī + d)/J_eq        (midpoint angle)
            Ī  = mean current over the step: the measured I_k advanced half a
                 step with the electrical model and the applied voltage
    correct e = θ_meas − θ⁻;  (θ, ω, d) += (l₁, l₂, l₃)·e

The predictor's acceleration and dI/dt are ctamd_model's equations (one right-
hand side for the suite: :mod:`ctamd_model.equations`, numpy face).

The gains are the current-estimator (predict, then correct) gains of the
linearised double integrator + constant disturbance, placed by Ackermann's
formula at z = exp(−ω_o·dt·{1, 1.1, 1.2}) (a slightly split triple pole at the
observer bandwidth ω_o).  The cogging stiffness (|k| ≤ 14 N·m/rad, i.e.
≈ 950 rad/s) is in the predictor itself, so the error dynamics only see its
linearisation error.  The current itself is taken from the sensor (optionally
low-passed) — it is measured directly and needs no estimate.

While a valve is latched (contact flag) its estimate is pinned to the contact
with ω = 0 and d = 0.  A NaN angle or current skips the correction (prediction
only) for that valve.
"""
from __future__ import annotations

import math

import numpy as np

from ctamd_model import ActuatorParams
from ctamd_model import equations as eq
from ctamd_model.jit import jitable

from .fastmodel import FastModel


@jitable
def predict(th, om, d, i0, v, dt, P, maps):
    """The predictor over one step (module doc), for arrays (numpy) or one valve (compiled):
    (θ⁻, ω⁻, dI/dt at the step's start).  ``maps``: a table shape's numpy maps, None for the
    sinusoid fast path."""
    if maps is None:
        k0 = eq.torque_factor_fast(th, P)
        kf1, tc1 = eq.torque_maps(th + (0.5 * dt) * om, P)
    else:
        k0 = maps(th)[0]
        kf1, tc1 = maps(th + (0.5 * dt) * om)
    didt = eq.current_rate(k0, om, i0, v, None, None, P)
    i_avg = i0 + (0.5 * dt) * didt
    a = eq.acceleration(kf1, tc1, om, i_avg, 0.0, None, d, P)
    return th + om * dt + (0.5 * dt * dt) * a, om + a * dt, didt


def _ackermann(A, Cp, poles):
    """Observer gain L with eig(A − L·Cp) = poles (Ackermann's formula)."""
    n = A.shape[0]
    coeffs = np.poly(poles)
    O = np.vstack([Cp @ np.linalg.matrix_power(A, i) for i in range(n)])
    phi = sum(c * np.linalg.matrix_power(A, n - i) for i, c in enumerate(coeffs))
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    return phi @ np.linalg.solve(O, e_n)


def observer_gains(dt: float, J: float, omega_o: float, spread=(1.0, 1.1, 1.2),
                   disturbance: bool = True) -> np.ndarray:
    """Current-estimator gains L (3,) for x=(θ, ω, d), A = [[1,dt,dt²/2J],[0,1,dt/J],[0,0,1]], C=[1,0,0].

    Error dynamics e⁺ = (I − L·C)·A·e = (A − L·C·A)·e; poles at exp(−ω_o·dt·spread).
    Without the disturbance state: the (θ, ω) double integrator, two poles, l₃ = 0.
    """
    A = np.array([[1.0, dt, dt * dt / (2 * J)], [0.0, 1.0, dt / J], [0.0, 0.0, 1.0]])
    if not disturbance:
        A = A[:2, :2]
        spread = spread[:2]
    C = np.zeros((1, A.shape[0]))
    C[0, 0] = 1.0
    poles = np.exp(-omega_o * dt * np.asarray(spread, dtype=float))
    L = _ackermann(A, C @ A, poles)
    return L if disturbance else np.array([L[0], L[1], 0.0])


class StateObserver:
    def __init__(self, p: ActuatorParams, n: int, dt: float, bandwidth_hz: float = 600.0,
                 disturbance: bool = True, current_filter_hz: float = 0.0):
        self.p = p
        self.fm = FastModel(p)
        self.n = int(n)
        self.dt = float(dt)
        self.J = p.J_eq
        self.omega_o = 2 * math.pi * float(bandwidth_hz)
        self.disturbance = bool(disturbance)
        self.L = observer_gains(self.dt, self.J, self.omega_o, disturbance=self.disturbance)
        self.alpha_i = 1.0 if current_filter_hz <= 0 else 1 - math.exp(-2 * math.pi * current_filter_hz * dt)
        self.theta = np.full(self.n, p.theta_m_seat)
        self.omega = np.zeros(self.n)
        self.dist = np.zeros(self.n)
        self.current = np.zeros(self.n)
        self.initialised = np.zeros(self.n, dtype=bool)

    def pin(self, mask, theta):
        """Pin valves in ``mask`` at angle ``theta`` (array or scalar) at rest, d = 0."""
        self.theta = np.where(mask, theta, self.theta)
        self.omega = np.where(mask, 0.0, self.omega)
        self.dist = np.where(mask, 0.0, self.dist)
        self.initialised |= mask

    def update(self, theta_meas, current_meas, voltage_applied, seat_mask=None, stop_mask=None):
        """Advance one control step to the new measurement and correct.

        voltage_applied: the voltage over the step that just ended (per valve,
        finite).  Returns (theta, omega, dist) estimates at the measurement instant.
        """
        fm, dt = self.fm, self.dt
        th_m = np.asarray(theta_meas, dtype=float)
        i_m = np.asarray(current_meas, dtype=float)
        v = voltage_applied
        ok = np.isfinite(th_m) & np.isfinite(i_m)
        all_ok = bool(ok.all())
        if not self.initialised.all():
            fresh = ok & ~self.initialised
            self.theta = np.where(fresh, th_m, self.theta)
            self.omega = np.where(fresh, 0.0, self.omega)
            self.dist = np.where(fresh, 0.0, self.dist)
            self.current = np.where(fresh, i_m, self.current)
            self.initialised |= fresh
        # predict over the step that just ended, with the previous current and the applied voltage
        th, om, d, i0 = self.theta, self.omega, self.dist, self.current
        th_p, om_p, didt = predict(th, om, d, i0, v, dt, fm.Pv, fm.torque_maps.shapes)
        e = th_m - th_p if all_ok else np.where(ok, th_m - th_p, 0.0)
        self.theta = th_p + self.L[0] * e
        self.omega = om_p + self.L[1] * e
        self.dist = d + self.L[2] * e if self.disturbance else d
        if all_ok:
            i_new = i_m
        else:
            i_new = np.where(np.isfinite(i_m), i_m, i0 + dt * didt)
        self.current = self.current + self.alpha_i * (i_new - self.current) if self.alpha_i < 1 else i_new
        if seat_mask is not None:
            m = seat_mask if all_ok else seat_mask & ok
            if m.any():
                self.pin(m, fm.seat)
        if stop_mask is not None:
            m = stop_mask if all_ok else stop_mask & ok
            if m.any():
                self.pin(m, fm.stop)
        return self.theta, self.omega, self.dist
