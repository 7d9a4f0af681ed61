"""A planned transition: dense solution, sampling at the control rate, metrics.

Sampling a phase-plane solution in time is exact to the model's own
discretisation: between two nodes ω² is linear in θ, i.e. the acceleration is
constant, so θ(t) = θ_i + θ̇_i·τ + ½·α_i·τ².  Current and voltage are
interpolated in time, the acceleration is the model's (ctamd_model.equations).
The metrics are ctamd_model's transition_metrics: the suite's 5–95 % rule and
supply energy per topology.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ctamd_model import SWITCH_COUNT, TransitionMetrics, cogging_torque, lift, torque_factor, transition_metrics
from ctamd_model import equations as eq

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
    def transition(self) -> TransitionMetrics:
        """The plan's transition metrics.  The coil is charged to the start current before
        t = 0 while the contact holds the valve: that ½·L·I₀² is drawn from the bus too."""
        p = self.problem
        return transition_metrics(p.suite.actuator, p.suite.drive, self.t, self.theta, self.omega, self.current,
                                  self.voltage, opening=p.direction == 'open', precharged=True)

    def metrics(self) -> dict:
        p = self.problem
        m = self.transition()
        sign = int(m.current_sign)
        return {
            'ohmic_loss': float(m.ohmic_loss),
            'supply_energy': float(m.supply_energy),
            't_5_95': float(m.t_5_95),
            'duration': float(m.duration),
            'landing_velocity': float(m.landing_velocity),
            'peak_current': float(m.peak_current),
            'peak_voltage': float(m.peak_voltage),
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
        al = _acceleration(a, th, om, cur, ext)
        return {'time': ts, 'theta_m': th, 'omega_m': om, 'alpha_m': al, 'lift': lift(a, th),
                'current': cur, 'voltage': volt, 'sample_period': dt}


def _acceleration(a, theta, omega, current, ext):
    """θ̈m by the model's equation, with its shape maps (the planner's kf and U are those too)."""
    return eq.acceleration(torque_factor(a, theta), cogging_torque(a, theta), omega, current, 0.0, None, ext,
                           eq.pack(a))


def plan_from_profile(method: str, grid: PhaseGrid, prof: Profile, **kw) -> Plan:
    om = grid.d * prof.omega
    alpha = _acceleration(grid.a, prof.theta, om, prof.current, prof.ext_torque)
    return Plan(method, grid.prob, prof.t.copy(), prof.theta.copy(), om, alpha, prof.current.copy(),
                prof.voltage.copy(), ext_torque=prof.ext_torque.copy(), **kw)
