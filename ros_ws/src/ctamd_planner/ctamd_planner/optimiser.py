"""Nelder–Mead over a few-knot current shape in the phase plane (the paper's method).

Parametrisation (``KnotShape``), over the powered stroke s ∈ [0, 1] (start
contact → far hump), split at mid-stroke:

    first half  (accelerate):  I = σ·|f_e(θ)|·q1(u)²
    second half (brake):       I = σ·a·|f_e(θ)|·q2(u)²·ramp(s)

- q1, q2 are natural cubic splines through K1, K2 knot values placed at
  Chebyshev points of each half (dense at the ends, where the optimum current
  is large and changes fastest);
- σ is the one current sign the actuator needs (−1 here): the square makes the
  plan one-sign BY CONSTRUCTION, whatever Nelder–Mead tries;
- |f_e| makes I vanish at mid-stroke on both sides, where the motor has no
  torque and current would only cost loss (also continuous across the halves);
- ramp(s) = min(1, (1 − s)/δ) brings the braking current to zero at the far
  hump over a width δ (a parameter, log-coded): the optimum brakes as late as
  the voltage allows, then the valve crosses the hump and latches on zero
  current;
- the last knot of q2 is fixed to 1 and its scale ``a`` is not searched but
  solved in closed form so the valve crosses the far hump at exactly the
  planned ``hump_velocity`` (the electrical work is linear in a).  So the
  energy/landing constraint is exact, and Nelder–Mead has no flat direction.

x = [q1 (K1 values), q2 (K2 − 1 values), log δ]: 10 numbers by default.

Constraints (5–95 % time, total time, peak current, bus voltage with L·dI/dt
and back-EMF, landing velocity, one sign) enter as an exact (L1) penalty with a
weight far above their Lagrange multipliers, so the penalised minimum sits ON
the binding constraint; the plan is made against (1 − time_margin)·limit so the
forward-simulated plan keeps a little slack.  A stalled valve (ω² ≤ 0 after the
start) scores a large value graded by the deficit, so the simplex can climb out.
Nelder–Mead is restarted from its best point (a fresh simplex) until a restart
improves by less than 1e-5 relative — plain NM stalls on these curved valleys.

What was tried and did worse (see README): pinning the braking current to zero
at the hump through the square (I ∝ (1 − s)² near the end: 40 % too much loss,
infeasible at 6000 rpm); a free scale on q2 (a flat direction: slower); a
position-in-time polynomial (the singular mid-stroke needs an exact symmetry
that a non-zero landing velocity breaks).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize

from .errors import Infeasible
from .phase_plane import PhaseGrid, Profile

PENALTY = 20.0        # J per unit of normalised violation (multipliers are ~1 J)
STALL_SCORE = 50.0


def _chebyshev(k):
    return (1.0 - np.cos(np.linspace(0.0, np.pi, k))) / 2.0


def _spline_basis(knots, u):
    B = np.empty((u.size, len(knots)))
    eye = np.eye(len(knots))
    for j in range(len(knots)):
        B[:, j] = CubicSpline(knots, eye[j], bc_type='natural')(u)
    return B


class KnotShape:
    """The few-parameter current shape; see the module docstring."""

    def __init__(self, grid: PhaseGrid, k1: int = 6, k2: int = 6, use_fe: bool = True, pos: bool = True):
        self.g = grid
        self.use_fe, self.pos = use_fe, pos
        self.passes = 3
        self.k1, self.k2 = k1, k2
        s, sm = grid.s, grid.s_mid
        idx = np.arange(s.size)
        self.first = idx <= grid.i_mid
        self.second = (idx > grid.i_mid) & grid.powered
        u1 = np.where(self.first, s / sm, 0.0)
        u2 = np.where(self.second, (s - sm) / (1.0 - sm), 0.0)
        a = grid.a
        fe = np.abs(grid.kf) / a.Kt if use_fe else np.ones_like(grid.s)
        self.B1 = _spline_basis(_chebyshev(k1), u1) * self.first[:, None]
        self.B2 = _spline_basis(_chebyshev(k2), u2) * self.second[:, None]
        self.fe = fe
        self.sign = grid.prob.sign
        self.n = k1 + k2 - 1

    def initial(self) -> np.ndarray:
        """A generic start: a strong push off the contact, a mild brake."""
        x = np.concatenate([np.full(self.k1, 6.0), np.full(self.k2 - 2, 4.0)])
        return x

    def parts(self, x):
        """Unlimited targets: first-half current and unit-scale second-half current."""
        x = np.asarray(x, dtype=float)
        q1 = x[:self.k1]
        q2 = np.concatenate([q1[-1:], x[self.k1:self.k1 + self.k2 - 2], [1.0]])
        h1, h2 = self.B1 @ q1, self.B2 @ q2
        if self.pos:
            h1, h2 = np.maximum(h1, 0.0), np.maximum(h2, 0.0)
        m1 = self.fe * h1 ** 2
        m1[0] = min(m1[0], self.g.start_current_max)
        m2 = self.fe * h2 ** 2
        m2[self.g.i_far:] = 0.0
        return m1, m2

    def slew_limit(self, m, prof):
        """Limit the rise and fall of |I| to what the bus voltage allows (vectorised).

        Along the path the magnitude m = σ·I may grow per interval by at most
        (V⁺ − R·m − σ·Kt·f_e·θ̇)·|Δθ|/(L·ω) and shrink by (R·m + σ·Kt·f_e·θ̇ − V⁻)·Δt/L,
        with ω the larger end speed of the interval from the previous pass
        (the voltage check's own rule).  A one-sided slew limit from the
        start is m_k = S_k + min_{j≤k}(m*_j − S_j) (S the cumulative step): a
        cumulative minimum, so it costs no Python loop; the fall is the same
        pass run backwards from the far hump, where the current must be zero.
        """
        g, a = self.g, self.g.a
        sg = self.sign
        vhi = 0.97 * (-g.vlo if sg < 0 else g.vhi)
        vlo = 0.97 * (-g.vhi if sg < 0 else g.vlo)
        emf = sg * g.kf * g.d * prof.omega
        # the voltage check sees L·slope·ω at both ends of an interval: limit with the larger ω
        om = np.maximum(prof.omega[1:], prof.omega[:-1])
        dt = np.abs(g.dth) / np.where(om > 0, om, np.inf)
        up = np.maximum(vhi - a.R * m[1:] - emf[1:], 0.0) * dt / a.L
        dn = np.maximum(a.R * m[:-1] + emf[:-1] - vlo, 0.0) * dt / a.L
        S = np.concatenate([[0.0], np.cumsum(up)])
        m = S + np.minimum.accumulate(m - S)
        D = np.concatenate([np.cumsum(dn[::-1])[::-1], [0.0]])   # steps from k to the end
        m = np.minimum(m, D + np.minimum.accumulate((m - D)[::-1])[::-1])
        return np.maximum(m, 0.0)

    def current(self, x):
        """(current on the grid, second-half scale a, Profile)."""
        g = self.g
        m1, m2 = self.parts(x)
        kw = g.kf * self.sign
        w1 = g.cumwork(kw * m1)[g.i_far]
        w2 = g.cumwork(kw * m2)[g.i_far]
        ext = g.ext_torque(np.zeros_like(g.theta))
        need = g.required_far_work(g.cumwork(ext)[g.i_far])
        a = (need - w1) / w2 if w2 != 0 else -1.0
        if a < 0:
            return self.sign * m1, a, None
        cur = self.sign * (m1 + a * m2)
        prof = g.evaluate(cur, ext=ext)
        for _ in range(self.passes):
            if prof.stalled:
                break
            if g.prob.gas_force_peak > 0:
                ext = g.ext_torque(prof.t)
                need = g.required_far_work(g.cumwork(ext)[g.i_far])
            m = self.slew_limit(m1 + a * m2, prof)
            cur = self.sign * m
            wl = g.cumwork(g.kf * cur)[g.i_far]
            # correct the brake scale for the work the limiter took away
            a = max(a + (need - wl) / w2, 0.0)
            prof = g.evaluate(cur, ext=ext)
        return cur, a, prof


def score(shape: KnotShape, x) -> float:
    cur, a, prof = shape.current(x)
    if a < 0:   # the first half alone overshoots the hump energy: would need a second sign
        return STALL_SCORE + 10.0 * min(-a, 1e3) / (1.0 + min(-a, 1e3))
    if prof is None or prof.stalled:
        om2 = prof.omega2 if prof is not None else shape.g.omega2_of(cur, 0.0)
        return STALL_SCORE + 10.0 + min(shape.g.stall_margin(om2), 1e3)
    pen = sum(max(0.0, v) for v in prof.violations.values())
    pen += max(0.0, abs(prof.hump_velocity / shape.g.prob.hump_velocity - 1.0) - 1e-4)
    return prof.loss + PENALTY * pen


@dataclass
class NMResult:
    x: np.ndarray
    current: np.ndarray
    profile: Profile
    evaluations: int
    wall_time: float
    restarts: int
    score: float


def nelder_mead(grid: PhaseGrid, x0=None, k1: int = 6, k2: int = 6, max_evaluations: int = 30000,
                tol: float = 1e-5, **shape_kw) -> NMResult:
    """Minimise the ohmic loss with scipy's Nelder–Mead; x0 warm-starts (same k1, k2)."""
    shape = KnotShape(grid, k1, k2, **shape_kw)
    t0 = time.perf_counter()
    n_eval = 0
    cands = [np.asarray(x0, dtype=float)] if x0 is not None and len(x0) == shape.n else []
    cands.append(shape.initial())
    best_x, best_f = None, np.inf
    for c in cands:
        f = score(shape, c)
        n_eval += 1
        if f < best_f:
            best_x, best_f = c, f
    restarts = 0
    while n_eval < max_evaluations:
        r = minimize(lambda z: score(shape, z), best_x, method='Nelder-Mead',
                     options={'maxfev': min(6000, max_evaluations - n_eval), 'xatol': 1e-7,
                              'fatol': 1e-10, 'adaptive': True})
        n_eval += r.nfev
        restarts += 1
        improved = best_f - r.fun
        if r.fun < best_f:
            best_x, best_f = r.x, r.fun
        if improved < tol * max(abs(best_f), 1e-6) and restarts >= 2:
            break
    cur, a, prof = shape.current(best_x)
    return NMResult(best_x, cur, prof, n_eval, time.perf_counter() - t0, restarts, best_f)


def explain_infeasible(grid: PhaseGrid, prof: Profile):
    """Raise Infeasible naming the worst violated limit of a best-effort profile."""
    name, v = prof.worst()
    if name == 'stall':
        raise Infeasible('current_limit', 'the valve cannot be moved over its hump within the drive limits')
    raise Infeasible(name, f'best plan exceeds the {name} limit by {100 * v:.1f} %')
