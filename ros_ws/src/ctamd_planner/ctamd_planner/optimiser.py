"""Nelder–Mead over a few-coefficient current shape in the phase plane (the paper's method).

Parametrisation (``BernsteinShape``): in each half-stroke the current magnitude
is a Bernstein polynomial of u = (θe/θe_contact)², the squared electrical angle
normalised to the contacts (u = 0 at mid-stroke, 1 at the seat and the stop):

    first half  (accelerate):  |I| = Σ_k w_k·b_k,n(u),   w_n = start current (≤ its cap)
    second half (brake):       |I| = a·Σ_k v_k·b_k,n(u), v_n = 0 (no current at the stop)

- w_k = x_k², v_k = x_k² ≥ 0, and the current carries the one sign σ the
  actuator needs (−1 here): the plan is one-sign BY CONSTRUCTION;
- u is even and smooth in θe, so |I| is smooth through mid-stroke, where the
  reference optimum has zero slope (I ∝ θe² there);
- a Bernstein polynomial with non-negative coefficients stays between its
  coefficients and cannot wiggle, so Nelder–Mead's moves change the shape
  gently (natural splines of the knot values, tried first, did not: docs/planner-research.md);
- the brake scale ``a`` is not searched but solved in closed form so the valve
  crosses the far hump at exactly ``hump_velocity`` (the work is linear in a);
- the result passes a vectorised voltage slew limiter, so the rise off the
  seat and the ramp-down before the far hump are what the bus allows.

Degree 6 per half gives x of 6 + 1 + 6 = 13 numbers: within ~1.5 % of the 80-node
SLSQP reference at 6000 rpm (degree 3: +32 %, 4: +8 %, 5: +2.3 %).

Constraints (5–95 % time, total time, peak current, bus voltage with L·dI/dt
and back-EMF, landing velocity, one sign) enter as an exact (L1) penalty with a
weight far above their Lagrange multipliers, so the penalised minimum sits ON
the binding constraint; the plan is made against (1 − time_margin)·limit so the
forward-simulated plan keeps a little slack.  A stalled valve (ω² ≤ 0 after the
start) scores a large value graded by the deficit, so the simplex can climb out.
Nelder–Mead is restarted from its best point (a fresh simplex) every
``restart_evaluations`` until a restart improves by less than ``tol`` relative —
plain NM stalls on these curved valleys.  At 6000 rpm that is ~21–24k
evaluations (~20 s on this machine): 0.2280 J; 40k would give 0.2279 J.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.special import comb
from scipy.optimize import minimize

from .phase_plane import GAS_TOL, PhaseGrid, Profile

PENALTY = 20.0        # J per unit of normalised violation (multipliers are ~1 J)
STALL_SCORE = 50.0
FINAL_GAS_PASSES = 40  # the gas fixed point of the final current (contracts by ~0.3 per pass)


def _bernstein(n, u):
    return np.stack([comb(n, k) * u ** k * (1.0 - u) ** (n - k) for k in range(n + 1)], axis=1)


class BernsteinShape:
    """The few-parameter current shape; see the module docstring."""

    def __init__(self, grid: PhaseGrid, degree: int = 6):
        self.g = grid
        self.passes = 3
        self.degree = degree
        a = grid.a
        idx = np.arange(grid.s.size)
        self.first = idx <= grid.i_mid
        self.second = (idx > grid.i_mid) & grid.powered
        u = np.clip((a.pole_pairs * grid.theta / np.radians(a.stop_deg)) ** 2, 0.0, 1.0)
        B = _bernstein(degree, u)
        self.B1 = B * self.first[:, None]
        self.B2 = B * self.second[:, None]
        self.sign = grid.prob.sign
        self.n = 2 * degree + 1

    def initial(self) -> np.ndarray:
        """A generic start: a strong push off the contact, a mild brake."""
        return np.full(self.n, 5.0)

    def parts(self, x):
        """Unlimited magnitudes: first-half current and unit-scale second-half current."""
        x = np.asarray(x, dtype=float)
        n = self.degree
        # The value at the contact (the start current) is bounded by what the
        # coil can carry before the contact lets go: cap·q²/(1 + q²) < cap.
        q = x[n] ** 2
        w1 = np.append(x[:n] ** 2, self.g.start_current_max * q / (1.0 + q))
        w2 = np.append(x[n + 1:] ** 2, 0.0)
        m1 = self.B1 @ w1
        m2 = self.B2 @ w2
        m2[self.g.i_far:] = 0.0
        return m1, m2

    def slew_limit(self, m, omega):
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
        emf = sg * g.kf * g.d * omega
        # the voltage check sees L·slope·ω at both ends of an interval: limit with the larger ω
        om = np.maximum(omega[1:], omega[:-1])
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
        gas = g.prob.gas_force_peak > 0
        m1, m2 = self.parts(x)
        kw = g.kf * self.sign
        w1 = g.cumwork(kw * m1)[g.i_far]
        w2 = g.cumwork(kw * m2)[g.i_far]
        # A gas force depends on time, which is not known yet: the first motion
        # runs without it, the passes below converge the fixed point on t(θ).
        ext = np.zeros_like(g.theta)
        need = g.required_far_work(0.0)
        a = (need - w1) / w2 if w2 != 0 else -1.0
        if a < 0:
            return self.sign * m1, a, None
        # The passes only need the speed along the path (and the time, for the
        # gas force): the full evaluation with voltages and metrics runs once, last.
        om2, omega, t, dt = g.motion(self.sign * (m1 + a * m2), ext)
        if gas:
            # The gas work at the first times, counted in the scale before the
            # first limited pass: braking for the far-hump energy without it
            # stalls the valve short of the hump.
            ext = g.ext_torque(t)
            need = g.required_far_work(g.cumwork(ext)[g.i_far])
            a = (need - w1) / w2
            if a < 0:
                return self.sign * m1, a, None
        # Fixed point: slew-limit the shape with the last speed profile, then
        # correct the brake scale for the work the limiter took away (and, with
        # a gas force, for the gas work at the new times).  The passes go on
        # through a stall: the slew limiter holds the current where ω = 0, and
        # t = ∞ past a stall means no gas work there (it has decayed), so the
        # next scale corrects it; the last profile decides.
        passes = 4 * self.passes if gas else self.passes
        moved = 0.0
        for k in range(passes):
            if gas and k:
                new = g.ext_torque(t)
                moved = float(np.max(np.abs(new - ext)))
                ext = new
                need = g.required_far_work(g.cumwork(ext)[g.i_far])
            cur = self.sign * self.slew_limit(m1 + a * m2, omega)
            da = (need - g.cumwork(g.kf * cur)[g.i_far]) / w2
            om2, omega, t, dt = g.motion(cur, ext)
            if abs(da) <= 1e-6 * max(a, 1e-3) and moved <= GAS_TOL:
                break
            a = max(a + da, 0.0)
        if gas:
            # The profile scored must be the gas fixed point of THIS current (what
            # re-verification computes): converge it, whatever hump speed results.
            for _ in range(FINAL_GAS_PASSES):
                new = g.ext_torque(t)
                moved = float(np.max(np.abs(new - ext)))
                ext = new
                om2, omega, t, dt = g.motion(cur, ext)
                if moved <= GAS_TOL:
                    break
        prof = g.finish(cur, None, om2, omega, t, dt, ext)
        return cur, a, prof


def score(shape: BernsteinShape, x) -> float:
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


def nelder_mead(grid: PhaseGrid, x0=None, degree: int = 6, max_evaluations: int = 40000,
                tol: float = 2e-4, restart_evaluations: int = 3000) -> NMResult:
    """Minimise the ohmic loss with scipy's Nelder–Mead; x0 warm-starts (same degree).

    The search starts from the better-scoring of x0 and the generic start; if it
    ends infeasible it is run again, with a budget of its own, from the other
    one (a warm start from a neighbour can lead into a region with no feasible
    plan, e.g. the nominal plan for a strong gas force).
    """
    shape = BernsteinShape(grid, degree)
    t0 = time.perf_counter()
    starts = [np.asarray(x0, dtype=float)] if x0 is not None and len(x0) == shape.n else []
    starts.append(shape.initial())
    scored = sorted(((score(shape, c), k, c) for k, c in enumerate(starts)), key=lambda e: (e[0], e[1]))
    n_eval, restarts = len(starts), 0
    best = None
    for f0, _, c in scored:
        x, f, ne, nr = _search(shape, c, f0, max_evaluations, tol, restart_evaluations)
        n_eval += ne
        restarts += nr
        cur, _, prof = shape.current(x)
        ok = prof is not None and prof.feasible
        if best is None or (ok, -f) > (best[0], -best[2]):
            best = (ok, x, f, cur, prof)
        if ok:
            break
    _, best_x, best_f, cur, prof = best
    return NMResult(best_x, cur, prof, n_eval, time.perf_counter() - t0, restarts, best_f)


def _search(shape: BernsteinShape, x, f, max_evaluations, tol, restart_evaluations):
    """Restarted Nelder–Mead from x (score f); returns (x, f, evaluations, restarts)."""
    n_eval = restarts = 0
    while n_eval < max_evaluations:
        r = minimize(lambda z: score(shape, z), x, method='Nelder-Mead',
                     options={'maxfev': min(restart_evaluations, max_evaluations - n_eval), 'xatol': 1e-7,
                              'fatol': 1e-10, 'adaptive': True})
        n_eval += r.nfev
        restarts += 1
        improved = f - r.fun
        if r.fun < f:
            x, f = r.x, r.fun
        if improved < tol * max(abs(f), 1e-6) and restarts >= 2:
            break
    return x, f, n_eval, restarts
