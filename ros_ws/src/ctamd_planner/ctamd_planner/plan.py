"""A planned transition: dense solution, sampling at the control rate, metrics.

Sampling a phase-plane solution in time is exact to the model's own
discretisation: between two nodes ω² is linear in θ, i.e. the acceleration is
constant, so θ(t) = θ_i + θ̇_i·τ + ½·α_i·τ².  The current is the plan's
piecewise-linear current in θ, read at θ(t); the acceleration is the model's
(ctamd_model.equations).

The voltage samples are what the plant needs: the driver applies sample k over
the control step [t_k, t_k + dt] (zero-order hold) and the plant integrates
L·dI/dt = V − R·I − k_f·θ̇ over it, so sample k is the coil equation
(ctamd_model.equations.coil_voltage) averaged over that step — Simpson's rule
for R·I + k_f·θ̇ along the planned path, and L·ΔI/dt for the inductive part,
exactly the current change the plan makes in that step.  A smoothed node
voltage interpolated in time does not: it under-drives every fast current
change (a plan replayed open loop landed 6 % late, docs/planner-research.md).
The plan's peak voltage is the larger of that of the samples and the grid's
one-sided node voltages (PhaseGrid.voltages), the voltage the bus must give.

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
    peak_voltage: float = float('nan')       # V, the one-sided node voltages' peak (Profile.peak_voltage)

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
            'peak_voltage': float(max(m.peak_voltage, self.peak_voltage)) if np.isfinite(self.peak_voltage)
            else float(m.peak_voltage),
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
        th, om, cur = self.state_at(ts)
        a = self.problem.suite.actuator
        ext = 0.0 if self.ext_torque is None else np.interp(ts, self.t, self.ext_torque)
        al = _acceleration(a, th, om, cur, ext)
        return {'time': ts, 'theta_m': th, 'omega_m': om, 'alpha_m': al, 'lift': lift(a, th),
                'current': cur, 'voltage': self.held_voltage(ts, dt), 'sample_period': dt}

    def state_at(self, ts):
        """(θm, θ̇m, I) at times ts: constant acceleration between nodes, I piecewise linear in θ."""
        ts = np.asarray(ts, dtype=float)
        i = np.clip(np.searchsorted(self.t, ts, side='right') - 1, 0, self.t.size - 2)
        tau = ts - self.t[i]
        acc = (self.omega[i + 1] - self.omega[i]) / np.maximum(self.t[i + 1] - self.t[i], 1e-300)
        th = self.theta[i] + self.omega[i] * tau + 0.5 * acc * tau ** 2
        om = self.omega[i] + acc * tau
        if self.method == 'baseline' or self.theta.size < 2:
            cur = np.interp(ts, self.t, self.current)       # the baseline is a trajectory in time
        else:
            d = 1.0 if self.theta[-1] >= self.theta[0] else -1.0
            cur = np.interp(d * th, d * self.theta, self.current)
        return th, om, cur

    def held_voltage(self, ts, dt):
        """The voltage to hold over [ts, ts + dt] (to the landing at most) so the coil follows the
        plan: the coil equation averaged over the step (see the module docstring)."""
        a = self.problem.suite.actuator
        P = eq.pack(a)
        t1 = np.minimum(ts + dt, self.t[-1])
        last = t1 <= ts          # the landing sample: hold the voltage of the step that ends there
        t0 = np.where(last, np.maximum(ts - dt, 0.0), ts)
        t1 = np.where(last, ts, t1)
        h = np.maximum(t1 - t0, 1e-300)
        parts = [self.state_at(x) for x in (t0, 0.5 * (t0 + t1), t1)]
        base = [eq.coil_voltage(torque_factor(a, th), om, cur, 0.0, P) for th, om, cur in parts]
        v_ind = a.L * (parts[2][2] - parts[0][2]) / h
        return (base[0] + 4.0 * base[1] + base[2]) / 6.0 + v_ind


def _acceleration(a, theta, omega, current, ext):
    """θ̈m by the model's equation, with its shape maps (the planner's kf and U are those too)."""
    return eq.acceleration(torque_factor(a, theta), cogging_torque(a, theta), omega, current, 0.0, None, ext,
                           eq.pack(a))


REFINE = 16     # the served plan's grid: each phase-plane interval split this many times


def plan_from_profile(method: str, grid: PhaseGrid, prof: Profile, refine: int = REFINE,
                      fine: PhaseGrid | None = None, **kw) -> Plan:
    """The plan of a solution: its piecewise-linear current evaluated on a grid ``refine`` times finer.

    The optimiser's grid (~500 nodes) takes ω² linear in θ over each interval; the
    plant integrates the true torques, and the unstable swing between the humps
    amplifies the difference: a 480-node plan replayed open loop at 3000 rpm landed
    0.8 ms early at 0.196 m/s instead of 0.148.  Re-evaluated 16× finer (a few ms) the
    same current's plan lands where the plant does; its metrics are the fine ones.  ``fine``: that
    finer grid of the same problem if the caller keeps one (the dense map does: ~1 ms to build)."""
    if refine > 1 and not prof.stalled:
        if fine is None:
            fine = PhaseGrid(grid.prob.replace(n_grid=grid.prob.n_grid * int(refine)))
        cur = np.interp(grid.d * fine.theta, grid.d * grid.theta, prof.current)
        fp = fine.evaluate(cur)
        if not fp.stalled:
            grid, prof = fine, fp
    om = grid.d * prof.omega
    alpha = _acceleration(grid.a, prof.theta, om, prof.current, prof.ext_torque)
    return Plan(method, grid.prob, prof.t.copy(), prof.theta.copy(), om, alpha, prof.current.copy(),
                prof.voltage.copy(), ext_torque=prof.ext_torque.copy(), peak_voltage=prof.peak_voltage, **kw)
