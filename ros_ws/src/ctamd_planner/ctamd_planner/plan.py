"""A planned transition: dense solution, sampling at the control rate, metrics.

Sampling a phase-plane solution in time is exact to the model's own
discretisation: between two nodes ω² is linear in θ, i.e. the acceleration is
constant, so θ(t) = θ_i + θ̇_i·τ + ½·α_i·τ².  Current is interpolated along θ,
voltage is recomputed from R·I + L·dI/dt + back-EMF.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ctamd_model import SWITCH_COUNT, cogging_torque, lift, ohmic_loss, torque_factor
from ctamd_model.metrics import current_sign
from ctamd_model import coil_energy as coil_supply_energy

from .phase_plane import PhaseGrid, Problem, Profile


@dataclass
class Plan:
    method: str
    problem: Problem
    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray          # signed θ̇m
    alpha: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    evaluations: int = 0
    wall_time: float = 0.0
    reference_gap: float = float('nan')
    extra: dict = field(default_factory=dict)
    ext_torque: np.ndarray | None = None     # N·m along +θ at the nodes (gas), None = none

    # -- metrics -------------------------------------------------------------
    def metrics(self) -> dict:
        p = self.problem
        a = p.suite.actuator
        x = lift(a, self.theta)
        fl = a.full_lift
        opening = p.direction == 'open'
        lo, hi = 0.05 * fl, 0.95 * fl
        t5 = np.interp(lo, x, self.t) if opening else np.interp(-lo, -x, self.t)
        t95 = np.interp(hi, x, self.t) if opening else np.interp(-hi, -x, self.t)
        sign = int(current_sign(self.current))
        return {
            'ohmic_loss': float(ohmic_loss(a, self.t, self.current)),
            'supply_energy': supply_energy(p, self.t, self.current, self.voltage),
            't_5_95': float(abs(t95 - t5)),
            'duration': float(self.t[-1] - self.t[0]),
            'landing_velocity': float(abs(a.r * self.omega[-1])),
            'peak_current': float(np.max(np.abs(self.current))),
            'peak_voltage': float(np.max(np.abs(self.voltage))),
            'current_sign': sign,
            'switches_needed': 4 if sign == 2 else SWITCH_COUNT['single_switch'],
            'evaluations': int(self.evaluations),
            'solve_wall_time': float(self.wall_time),
            'reference_gap': float(self.reference_gap),
            't_5_95_limit': float(p.t_5_95_limit),
            'duration_limit': float(p.total_time_limit),
        }

    def sample(self, rate_hz: float) -> dict:
        """Arrays at a uniform period 1/rate from 0 to the landing (last sample at landing)."""
        dt = 1.0 / rate_hz
        n = int(np.floor(self.t[-1] / dt + 1e-9)) + 1
        ts = np.arange(n) * dt
        if ts[-1] < self.t[-1] - 1e-12:
            ts = np.append(ts, self.t[-1])
        i = np.clip(np.searchsorted(self.t, ts, side='right') - 1, 0, self.t.size - 2)
        tau = ts - self.t[i]
        acc = (self.omega[i + 1] - self.omega[i]) / np.maximum(self.t[i + 1] - self.t[i], 1e-300)
        th = self.theta[i] + self.omega[i] * tau + 0.5 * acc * tau ** 2
        om = self.omega[i] + acc * tau
        cur = np.interp(ts, self.t, self.current)
        volt = np.interp(ts, self.t, self.voltage)
        a = self.problem.suite.actuator
        ext = 0.0 if self.ext_torque is None else np.interp(ts, self.t, self.ext_torque)
        al = (cogging_torque(a, th) + torque_factor(a, th) * cur + ext) / a.J_eq
        return {'time': ts, 'theta_m': th, 'omega_m': om, 'alpha_m': al, 'lift': lift(a, th),
                'current': cur, 'voltage': volt, 'sample_period': dt}


def supply_energy(p: Problem, t, current, voltage) -> float:
    """Energy drawn from the bus by the chosen topology (clamp losses counted).

    H-bridge and asymmetric half-bridge are regenerative: ∫V·I dt.  A single
    low-side switch applies +Vbus (on) or −Vclamp (off) in the current's sense;
    at duty d the bus gives d·Vbus·|I| and nothing comes back.  The coil is
    charged to the start current before t = 0 while the contact holds the
    valve: that ½·L·I₀² comes from the bus too (its ramp's R·I² is not counted,
    as in the ohmic loss).
    """
    dr = p.suite.drive
    t, current, voltage = map(np.asarray, (t, current, voltage))
    stored = 0.5 * p.suite.actuator.L * float(current[0]) ** 2
    if dr.topology != 'single_switch':
        return float(coil_supply_energy(t, voltage, current)) + stored
    s = np.sign(current)
    d = np.clip((s * voltage + dr.clamp_voltage) / (dr.bus_voltage + dr.clamp_voltage), 0.0, 1.0)
    return float(np.trapezoid(d * dr.bus_voltage * np.abs(current), t)) + stored


def plan_from_profile(method: str, grid: PhaseGrid, prof: Profile, **kw) -> Plan:
    a = grid.a
    om = grid.d * prof.omega
    alpha = (cogging_torque(a, prof.theta) + grid.kf * prof.current + prof.ext_torque) / a.J_eq
    return Plan(method, grid.prob, prof.t.copy(), prof.theta.copy(), om, alpha, prof.current.copy(),
                prof.voltage.copy(), ext_torque=prof.ext_torque.copy(), **kw)
