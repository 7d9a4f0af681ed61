"""Trajectory tracking at the control rate (vectorised over valves, no rclpy).

Structure (per valve in transition; latched valves get 0 V and no current):

1. **Reference** from the plan at plan time τ: θr, ωr, Ir, Vr (+ the learned
   feedforward current u(τ) of the ILC, if on).
2. **Position/velocity feedback → torque → current.**  A PD in torque units on
   the observer's estimate plus cancellation of the estimated disturbance:

       T_fb = J_eq·(k_p·(θr − θ̂) + k_d·(ωr − ω̂)) − g_d·d̂

   turned into current by the regularised inverse of the torque factor
   k_f = Kt·f_e(θ̂):  ΔI = T_fb·k_f/(k_f² + (ε·Kt)²).  At mid-stroke, where the
   motor has no torque, the feedback fades out smoothly instead of dividing by
   zero; |ΔI| ≤ fb_current_max.
3. **Current reference** I* = Ir + u + ΔI, clamped to the drive: one-sign
   topologies get no current of the other sign (I*·s ≥ 0), and |I*| ≤
   current_margin·limit.
4. **Current loop**: V = Vr + (k_f(θ̂)·ω̂ − k_f(θr)·ωr) + R·(I* − Ir) + L·du/dt
   + K_p,i·(I* − I) + x_i — the plan's voltage, corrected for the actual
   back-EMF and the extra current, plus a PI on the current error.  The PI
   gains cancel the coil's pole (K_i/K_p = R/L) at a bandwidth ω_c.  The
   output is limited so that the coil model's one-step prediction of |I|
   stays below current_guard·limit (the drive trips at the limit, and the
   plan's own voltage would otherwise push a clamped current past it), then
   saturated at the bus (±V_bus; the drive model decides what a one-sign
   stage can really apply).  The integrator uses back-calculation
   anti-windup: ẋ_i = K_i·e + (V_sat − V_unsat)·K_i/K_p.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ctamd_model import ActuatorParams, DriveParams
from ctamd_model import equations as eq
from ctamd_model.jit import jitable, where

from .fastmodel import FastModel

# the law's constants, packed (TrackingController.K)
(K_JKP, K_JKD, K_GD, K_EPS2, K_FBMAX, K_IMAX, K_SIGN, K_R, K_KPI, K_L_DT, K_IGUARD, K_VMAX, K_DT, K_KII, K_KAW,
 K_L) = range(16)


@jitable
def tracking_law(kf_hat, kf_ref, theta_r, omega_r, current_r, voltage_r, theta_hat, omega_hat, dist_hat,
                 current_meas, x_i, fb_enable, ff_current, ff_didt, K, P):
    """The control law of one step (module doc), for arrays (numpy) or one valve (compiled):
    (V saturated, I*, I_ff, next integrator state).  kf_hat, kf_ref: k_f at θ̂ and θr."""
    t_fb = K[K_JKP] * (theta_r - theta_hat) + K[K_JKD] * (omega_r - omega_hat)
    if K[K_GD] != 0.0:
        t_fb = t_fb - K[K_GD] * dist_hat
    d_i = np.minimum(np.maximum(t_fb * kf_hat / (kf_hat * kf_hat + K[K_EPS2]), -K[K_FBMAX]), K[K_FBMAX])
    if fb_enable is not None:
        d_i = where(fb_enable, d_i, 0.0)
    i_ff = current_r
    if ff_current is not None:
        i_ff = current_r + ff_current
    i_ref = np.minimum(np.maximum(i_ff + d_i, -K[K_IMAX]), K[K_IMAX])
    if K[K_SIGN] != 0.0:
        i_ref = where(i_ref * K[K_SIGN] < 0, 0.0, i_ref)
    e = i_ref - current_meas
    v_un = voltage_r + kf_hat * omega_hat - kf_ref * omega_r + K[K_R] * (i_ref - current_r) + K[K_KPI] * e + x_i
    if ff_didt is not None:
        v_un = v_un + K[K_L] * ff_didt
    # one-step current guard: the voltage may not drive |I| beyond current_guard·limit
    # within the next step (the coil equation solved for V), whatever the references say
    base = eq.coil_voltage(kf_hat, omega_hat, current_meas, 0.0, P)     # holds the current
    lo = base + K[K_L_DT] * (-K[K_IGUARD] - current_meas)
    hi = base + K[K_L_DT] * (K[K_IGUARD] - current_meas)
    v = np.minimum(np.maximum(np.minimum(np.maximum(v_un, lo), hi), -K[K_VMAX]), K[K_VMAX])
    x_next = x_i + K[K_DT] * (K[K_KII] * e + K[K_KAW] * (v - v_un))
    return v, i_ref, i_ff, x_next


@dataclass(frozen=True)
class ControllerGains:
    position_bandwidth_hz: float = 250.0   # PD natural frequency
    position_damping: float = 0.9
    disturbance_gain: float = 1.0          # g_d: 1 cancels the observer's disturbance estimate
    fb_epsilon: float = 0.3                # ε, regularisation of 1/f_e (fraction of Kt)
    fb_current_max: float = 40.0           # A, |ΔI| cap
    current_bandwidth_hz: float = 1000.0   # PI crossover
    current_margin: float = 0.95           # |I*| ≤ margin·current_limit
    current_guard: float = 0.98            # the voltage never drives |I| past guard·limit in one step
    voltage_margin: float = 1.0            # |V| ≤ margin·bus_voltage

    def __post_init__(self):
        for n in ('position_bandwidth_hz', 'position_damping', 'fb_epsilon', 'current_bandwidth_hz',
                  'current_margin', 'current_guard', 'voltage_margin'):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f'ControllerGains.{n} must be finite and > 0, got {v!r}')
        for n in ('disturbance_gain', 'fb_current_max'):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f'ControllerGains.{n} must be finite and >= 0, got {v!r}')


@dataclass
class ControlOutput:
    voltage: np.ndarray        # V per valve (saturated)
    current_ref: np.ndarray    # A, I*
    feedback_current: np.ndarray  # A, ΔI (what the ILC learns from)


class TrackingController:
    def __init__(self, p: ActuatorParams, drive: DriveParams, n: int, dt: float,
                 gains: ControllerGains = ControllerGains()):
        self.p, self.drive, self.n, self.dt = p, drive, int(n), float(dt)
        self.fm = FastModel(p)
        self.g = gains
        wp = 2 * math.pi * gains.position_bandwidth_hz
        self.kp = wp * wp
        self.kd = 2 * gains.position_damping * wp
        wc = 2 * math.pi * gains.current_bandwidth_hz
        self.kp_i = p.L * wc
        self.ki_i = p.R * wc
        self.k_aw = self.ki_i / self.kp_i
        self.eps2 = (gains.fb_epsilon * p.Kt) ** 2
        self.i_max = gains.current_margin * drive.current_limit
        self.i_guard = gains.current_guard * drive.current_limit
        self.v_max = gains.voltage_margin * drive.bus_voltage
        self.sign = drive.current_sign if drive.unipolar else 0
        self.K = (self.fm.J * self.kp, self.fm.J * self.kd, float(gains.disturbance_gain), self.eps2,
                  float(gains.fb_current_max), self.i_max, float(self.sign), self.fm.R, self.kp_i, self.fm.L / self.dt,
                  self.i_guard, self.v_max, self.dt, self.ki_i, self.k_aw, self.fm.L)
        self.x_i = np.zeros(self.n)

    def reset(self, mask=None):
        if mask is None:
            self.x_i[:] = 0.0
        else:
            self.x_i = np.where(np.asarray(mask, dtype=bool), 0.0, self.x_i)

    def clamp_current(self, i):
        i = np.clip(i, -self.i_max, self.i_max)
        if self.sign:
            i = np.where(i * self.sign < 0, 0.0, i)
        return i

    def compute(self, active, theta_r, omega_r, current_r, voltage_r, theta_hat, omega_hat, dist_hat,
                current_meas, ff_current=None, ff_didt=None, fb_enable=None) -> ControlOutput:
        """One step for all valves.  Inactive valves: 0 V, integrator reset.

        All inputs are finite float arrays (the caller replaces NaN).
        """
        fm = self.fm
        v, i_ref, i_ff, x_next = tracking_law(fm.kf(theta_hat), fm.kf(theta_r), theta_r, omega_r, current_r, voltage_r,
                                              theta_hat, omega_hat, dist_hat, current_meas, self.x_i, fb_enable,
                                              ff_current, ff_didt, self.K, fm.Pv)
        self.x_i = np.where(active, x_next, 0.0)
        v = np.where(active, v, 0.0)
        i_ref = np.where(active, i_ref, 0.0)
        return ControlOutput(v, i_ref, np.where(active, i_ref - i_ff, 0.0))


class IterativeLearning:
    """Cycle-to-cycle learning of a feedforward current per (valve, direction).

    After each completed transition j of a valve in a direction, with the
    feedback current ΔI_j(τ) that the loop had to add:

        u_{j+1}(τ) = Q[ u_j(τ + λ) + γ·ΔI_j(τ + λ) ]

    (feedback-error learning): the feedforward absorbs what the feedback
    supplied, so the feedback — and with it the tracking error — shrinks
    cycle over cycle.  λ (``lead_steps``) shifts the update earlier by the
    current loop's lag; Q is a zero-phase moving average (``smooth_steps``
    wide, forward and backward) that keeps the update from amplifying noise
    at high frequency; |u| ≤ ``max_current``.  The learned curve belongs to
    one plan: a new plan for the (valve, direction) resets it.  Only events
    that completed without a fault are learned from.
    """

    def __init__(self, n: int, gain: float = 0.5, lead_steps: int = 2, smooth_steps: int = 5,
                 max_current: float = 30.0):
        self.n = int(n)
        self.gain, self.lead, self.smooth = float(gain), int(lead_steps), int(smooth_steps)
        self.max_current = float(max_current)
        self.u: dict[tuple[int, str], np.ndarray] = {}
        self.plan_id: dict[tuple[int, str], int] = {}
        self.updates: dict[tuple[int, str], int] = {}
        self._rec: dict[int, list] = {}

    def feedforward(self, i: int, direction: str, plan_id: int, length: int) -> np.ndarray:
        key = (i, direction)
        if self.plan_id.get(key) != plan_id or self.u.get(key, np.zeros(0)).size != length:
            self.u[key] = np.zeros(length)
            self.plan_id[key] = plan_id
            self.updates[key] = 0
        return self.u[key]

    def record(self, i: int, j: int, fb_current: float):
        buf = self._rec.get(i)
        if buf is not None and 0 <= j < len(buf):
            buf[j] = fb_current

    def begin(self, i: int, length: int):
        self._rec[i] = np.zeros(length)

    def _q(self, x):
        w = max(1, self.smooth)
        if w == 1:
            return x
        k = np.ones(w) / w
        y = np.convolve(np.pad(x, (w, w), mode='edge'), k, mode='same')[w:-w]
        y = np.convolve(np.pad(y[::-1], (w, w), mode='edge'), k, mode='same')[w:-w][::-1]
        return y

    def end(self, i: int, direction: str, plan_id: int, learn: bool):
        buf = self._rec.pop(i, None)
        key = (i, direction)
        if buf is None or not learn or self.plan_id.get(key) != plan_id:
            return
        u = self.u[key]
        e = np.zeros_like(u)
        m = min(u.size, buf.size)
        e[:m] = buf[:m]
        shifted = np.concatenate([(u + self.gain * e)[self.lead:], np.repeat((u + self.gain * e)[-1:], self.lead)])
        new = np.clip(self._q(shifted), -self.max_current, self.max_current)
        self.u[key] = new
        self.updates[key] = self.updates.get(key, 0) + 1
