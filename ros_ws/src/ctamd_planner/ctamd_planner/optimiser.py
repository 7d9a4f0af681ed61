"""Nelder–Mead over a few-coefficient current shape in the phase plane (the paper's method).

Parametrisation (``BernsteinShape``): in each half-stroke the current magnitude
is a Bernstein polynomial of u = (θe/θe_contact)², the squared electrical angle
normalised to the contacts (u = 0 at mid-stroke, 1 at the seat and the stop),
and past the far hump a third, short one:

    first half  (accelerate):   |I| = Σ_k w_k·b_k,n(u),    w_n = start current (≤ its cap)
    to the far hump (brake):    |I| = a·Σ_k v_k·b_k,n(u),  a solved (below)
    past the far hump (brake):  |I| = Σ_k c_k·b_k,3(s),    c_3 = 0 (no current at the contact),
                                s = 0 at the far hump, 1 at the contact

- w_k = x_k², v_k = x_k², c_k = x_k² ≥ 0, and the current carries the one sign σ the
  actuator needs (−1 here): the plan is one-sign BY CONSTRUCTION;
- u is even and smooth in θe, so |I| is smooth through mid-stroke, where the
  optimum has zero slope (I ∝ θe² there);
- a Bernstein polynomial with non-negative coefficients stays between its
  coefficients and cannot wiggle, so Nelder–Mead's moves change the shape
  gently (natural splines of the knot values, tried first, did not: docs/planner-research.md);
- the brake scale ``a`` is not searched but solved in closed form so the valve
  crosses the far hump at f·``hump_velocity``, f = 1 + x_h² ≥ 1 searched (the work is
  linear in a): the crossing is an inequality, and past the hump the third segment
  brakes the faster fall onto the landing limit (at 6000 rpm the optimum crosses at
  ~0.4 m/s: ~14 % below crossing at exactly 0.12 m/s with no current after it);
- the result passes a voltage slew limiter, so the rise off the seat and every
  ramp-down are what the bus allows.

- the first half starts with a breakaway kick: a cubic Bernstein over the first s_k of the
  stroke (s_k searched) from the start current to zero — the slow breakaway near the seat,
  where I²R/ω costs most, is resolved by it (at 3000 rpm the loss halves).

Degree 6 per half and 3 past the hump: x holds 6 + 4 (kick) + 6 + 1 + 3 = 20 numbers.

Constraints (5–95 % time, total time, peak current, bus voltage with L·dI/dt
and back-EMF, landing velocity, far-hump speed, one sign) enter as an exact (L1)
penalty with a weight far above their Lagrange multipliers, so the penalised
minimum sits ON the binding constraint; the plan is made against
(1 − time_margin)·limit so the forward-simulated plan keeps a little slack.  A
stalled valve (ω² ≤ 0 after the start) scores a large value graded by the
deficit, so the simplex can climb out.  Nelder–Mead is restarted from its best
point (a fresh simplex) every ``restart_evaluations`` until a restart improves by
less than ``tol`` relative — plain NM stalls on these curved valleys.

Speed: the objective (shape → slew limit → fixed-point passes → ctamd_model.phase's
evaluation → score) is written once in numba-compatible numpy (:func:`shape_score`);
the search compiles it together with the Nelder–Mead loop itself (scipy's adaptive
variant, :func:`nelder_mead_loop`) into one numba kernel with ``nogil``, so no Python
runs per evaluation and solver threads run on all cores.  Without numba the same
lines run as numpy under scipy's Nelder–Mead.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.special import comb
from scipy.optimize import minimize

from ctamd_model import phase
from ctamd_model.jit import FINGERPRINT, available, cummin, jitable, njit

from .phase_plane import GAS_TOL, PhaseGrid, Profile

PENALTY = 20.0        # J per unit of normalised violation (multipliers are ~1 J)
STALL_SCORE = 50.0
FINAL_GAS_PASSES = 40  # the gas fixed point of the final current (contracts by ~0.3 per pass)
SLEW_VOLTAGE = 0.99     # the slew limiter plans to this fraction of the bus (0.97: +1 % at 4500 rpm, 1.0: +0.3 %)
TAIL_DEGREE = 3        # the post-hump brake: Bernstein of this degree, zero at the contact

# the shape's float pack
(S_DEGREE, S_TAIL, S_SIGN, S_VHI, S_VLO, S_PASSES, S_START_MAX) = range(7)
S_SIZE = 7
KICK_PARAMETERS = 4     # start current, two inner kick coefficients, kick length


def _bernstein(n, u):
    return np.stack([comb(n, k) * u ** k * (1.0 - u) ** (n - k) for k in range(n + 1)], axis=1)


# -- the objective, once: numpy face for tests and diagnosis, compiled for the search -------------
@jitable
def slew_limit(m, omega, kf, dth, G, S):
    """Limit the rise and fall of |I| to what the bus voltage allows (no loop in numpy code).

    Along the path the magnitude m = σ·I may grow per interval by at most
    (V⁺ − R·m − σ·k_f·θ̇)·|Δθ|/(L·ω) and shrink by (R·m + σ·k_f·θ̇ − V⁻)·Δt/L,
    with ω the larger end speed of the interval from the previous pass
    (the voltage check's own rule).  A one-sided slew limit from the
    start is m_k = S_k + min_{j≤k}(m*_j − S_j) (S the cumulative step): a
    running minimum; the fall is the same pass run backwards from the
    contact, where the current is zero.
    """
    R, L = G[phase.G_RES], G[phase.G_L]
    emf = S[S_SIGN] * kf * G[phase.G_D] * omega
    om = np.maximum(omega[1:], omega[:-1])
    dt = np.where(om > 0.0, np.abs(dth) / om, 0.0 * om)
    up = np.maximum(S[S_VHI] - R * m[1:] - emf[1:], 0.0) * dt / L
    dn = np.maximum(R * m[:-1] + emf[:-1] - S[S_VLO], 0.0) * dt / L
    n = m.shape[0]
    cs = np.zeros(n)
    cs[1:] = np.cumsum(up)
    m = cs + cummin(m - cs)
    D = np.zeros(n)
    D[:-1] = np.cumsum(dn[::-1])[::-1]                      # steps from k to the end
    m = np.minimum(m, D + cummin((m - D)[::-1])[::-1])
    return np.maximum(m, 0.0)


@jitable
def shape_parts(x, B1, B2, Bt, sp, S):
    """(first-half magnitude, unit-scale pre-hump brake, post-hump brake, far-hump speed factor).

    The first half is the breakaway kick plus the Bernstein polynomial of u (zero at the seat):
    the kick is a cubic Bernstein in σ = s/s_k over the first s_k of the stroke (s_k searched)
    from the start current (cap·q²/(1 + q²)) to zero, so a short strong push off the contact,
    which the optimum uses at every speed, does not drag a slow decay into the stroke."""
    n, nt = int(S[S_DEGREE]), int(S[S_TAIL])
    w1 = np.zeros(n + 1)
    w1[:n] = x[:n] ** 2
    q = x[n] ** 2
    k0 = S[S_START_MAX] * q / (1.0 + q)
    k1, k2 = x[n + 1] ** 2, x[n + 2] ** 2
    sk = min(max(0.01 * x[n + 3] ** 2, 1e-3), 0.5)
    o = n + 4
    w2 = np.zeros(n + 1)
    w2[:n] = x[o:o + n] ** 2
    c = np.zeros(nt + 1)
    c[:nt] = x[o + n + 1:o + n + 1 + nt] ** 2
    sig = np.minimum(sp / sk, 1.0)
    r = 1.0 - sig
    kick = k0 * r * r * r + 3.0 * k1 * sig * r * r + 3.0 * k2 * sig * sig * r
    return np.dot(B1, w1) + kick, np.dot(B2, w2), np.dot(Bt, c), 1.0 + x[o + n] ** 2


@jitable
def shape_current(x, B1, B2, Bt, sp, kf, U, dth, G, S):
    """(current, brake scale a, ω², ω, t, dt, external torque, ok, gas residual); ok False: a < 0
    (the first half alone overshoots the far-hump energy); the gas residual (N·m) is the last
    fixed-point change: above GAS_TOL the passes did not converge (PhaseGrid.evaluate then
    marches the gas node by node, to a different profile)."""
    sg = S[S_SIGN]
    gas = G[phase.G_GAS] > 0.0
    ifar = int(G[phase.G_IFAR])
    m1, m2, m3, fv = shape_parts(x, B1, B2, Bt, sp, S)
    w1 = phase.cumwork(kf * sg * m1, dth)[ifar]
    w2 = phase.cumwork(kf * sg * m2, dth)[ifar]
    # the brake scale gives ω(θ_far) = fv·ω_min in closed form (the work is linear in it)
    om_t = fv * G[phase.G_VHUMP] / G[phase.G_R_ARM]
    e_far = 0.5 * G[phase.G_J] * om_t * om_t + U[ifar] - U[0]
    ext = np.zeros(kf.shape[0])
    need = e_far
    a = (need - w1) / w2 if w2 != 0.0 else -1.0
    cur = sg * m1
    if a < 0.0:
        z = np.zeros(kf.shape[0])
        return cur, a, z, z, z, z[1:], ext, False, 0.0
    # The passes only need the speed along the path (and the time, for the gas force).
    om2, omega, t, dt = phase.motion(sg * (m1 + a * m2 + m3), ext, kf, U, dth, G)
    if gas:
        # the gas work at the first times, counted in the scale before the first limited
        # pass: braking for the far-hump energy without it stalls the valve short of the hump
        ext = phase.gas_torque(t, G)
        need = e_far - phase.cumwork(ext, dth)[ifar]
        a = (need - w1) / w2
        if a < 0.0:
            z = np.zeros(kf.shape[0])
            return cur, a, z, z, z, z[1:], ext, False, 0.0
    # Fixed point: slew-limit the shape with the last speed profile, then correct the brake
    # scale for the work the limiter took away (and, with a gas force, for the gas work at the
    # new times).  The passes go on through a stall: the slew limiter holds the current where
    # ω = 0, and t = ∞ past a stall means no gas work there, so the next scale corrects it.
    passes = int(S[S_PASSES]) * (4 if gas else 1)
    moved = 0.0
    for k in range(passes):
        if gas and k > 0:
            new = phase.gas_torque(t, G)
            moved = np.max(np.abs(new - ext))
            ext = new
            need = e_far - phase.cumwork(ext, dth)[ifar]
        cur = sg * slew_limit(m1 + a * m2 + m3, omega, kf, dth, G, S)
        da = (need - phase.cumwork(kf * cur, dth)[ifar]) / w2
        om2, omega, t, dt = phase.motion(cur, ext, kf, U, dth, G)
        if abs(da) <= 1e-6 * max(a, 1e-3) and moved <= GAS_TOL:
            break
        a = max(a + da, 0.0)
    if gas:
        # the profile scored is the gas fixed point of THIS current (what re-verification computes)
        for _ in range(FINAL_GAS_PASSES):
            new = phase.gas_torque(t, G)
            moved = np.max(np.abs(new - ext))
            ext = new
            om2, omega, t, dt = phase.motion(cur, ext, kf, U, dth, G)
            if moved <= GAS_TOL:
                break
    return cur, a, om2, omega, t, dt, ext, True, moved


@jitable
def shape_score(x, B1, B2, Bt, sp, kf, U, dth, G, P, S):
    """Loss + exact penalty of the violations; a graded large value for a stall."""
    cur, a, om2, omega, t, dt, ext, ok, moved = shape_current(x, B1, B2, Bt, sp, kf, U, dth, G, S)
    if not ok:
        e = min(-a, 1e3)
        return STALL_SCORE + 10.0 * e / (1.0 + e)
    if moved > GAS_TOL:         # no converged gas fixed point: not a plan verification would accept
        e = min(moved / GAS_TOL, 1e6)
        return STALL_SCORE + 5.0 * e / (1.0 + e)
    if np.any(om2[1:] <= 0.0) or not t[t.shape[0] - 1] < np.inf:
        ref = (G[phase.G_VHUMP] / G[phase.G_R_ARM]) ** 2
        return STALL_SCORE + 10.0 + min(np.max((0.05 * ref - om2[1:]) / ref), 1e3)
    thdot = G[phase.G_D] * omega
    base, v_r, v_l = phase.voltages(cur, thdot, (cur[1:] - cur[:-1]) / dth, kf, G, P)
    v = phase.violations(cur, omega, t, v_r, v_l, G)
    return phase.loss(cur, dt, G) + PENALTY * np.sum(np.maximum(v, 0.0))


@jitable
def nelder_mead_loop(x0, maxfev, xatol, fatol, B1, B2, Bt, sp, kf, U, dth, G, P, S):
    """scipy's adaptive Nelder–Mead (the same moves, initial simplex and stopping rule), as a
    loop that numba compiles with the score inlined: (best x, its score, evaluations)."""
    n = x0.shape[0]
    rho, chi, psi, sigma = 1.0, 1.0 + 2.0 / n, 0.75 - 1.0 / (2.0 * n), 1.0 - 1.0 / n
    sim = np.empty((n + 1, n))
    fs = np.empty(n + 1)
    sim[0] = x0
    for k in range(n):
        y = x0.copy()
        y[k] = 1.05 * y[k] if y[k] != 0.0 else 0.00025
        sim[k + 1] = y
    for k in range(n + 1):
        fs[k] = shape_score(sim[k], B1, B2, Bt, sp, kf, U, dth, G, P, S)
    nfev = n + 1
    while nfev < maxfev:
        order = np.argsort(fs)
        sim = sim[order]
        fs = fs[order]
        if np.max(np.abs(sim[1:] - sim[0])) <= xatol and np.max(np.abs(fs[0] - fs[1:])) <= fatol:
            break
        xbar = np.zeros(n)
        for k in range(n):
            xbar += sim[k]
        xbar /= n
        xr = (1.0 + rho) * xbar - rho * sim[n]
        fxr = shape_score(xr, B1, B2, Bt, sp, kf, U, dth, G, P, S)
        nfev += 1
        shrink = False
        if fxr < fs[0]:
            xe = (1.0 + rho * chi) * xbar - rho * chi * sim[n]
            fxe = shape_score(xe, B1, B2, Bt, sp, kf, U, dth, G, P, S)
            nfev += 1
            if fxe < fxr:
                sim[n], fs[n] = xe, fxe
            else:
                sim[n], fs[n] = xr, fxr
        elif fxr < fs[n - 1]:
            sim[n], fs[n] = xr, fxr
        elif fxr < fs[n]:
            xc = (1.0 + psi * rho) * xbar - psi * rho * sim[n]
            fxc = shape_score(xc, B1, B2, Bt, sp, kf, U, dth, G, P, S)
            nfev += 1
            if fxc <= fxr:
                sim[n], fs[n] = xc, fxc
            else:
                shrink = True
        else:
            xcc = (1.0 - psi) * xbar + psi * sim[n]
            fxcc = shape_score(xcc, B1, B2, Bt, sp, kf, U, dth, G, P, S)
            nfev += 1
            if fxcc < fs[n]:
                sim[n], fs[n] = xcc, fxcc
            else:
                shrink = True
        if shrink:
            for j in range(1, n + 1):
                sim[j] = sim[0] + sigma * (sim[j] - sim[0])
                fs[j] = shape_score(sim[j], B1, B2, Bt, sp, kf, U, dth, G, P, S)
            nfev += n
    k = np.argmin(fs)
    return sim[k].copy(), fs[k], nfev


def _build(fingerprint):
    @njit(nogil=True, cache=True)
    def score_c(x, B1, B2, Bt, sp, kf, U, dth, G, P, S):
        if fingerprint == 0:        # never: ties the cache to ctamd_model's source
            return 0.0
        return shape_score(x, B1, B2, Bt, sp, kf, U, dth, G, P, S)

    @njit(nogil=True, cache=True)
    def current_c(x, B1, B2, Bt, sp, kf, U, dth, G, S):
        if fingerprint == 0:
            x = x * 1.0
        return shape_current(x, B1, B2, Bt, sp, kf, U, dth, G, S)

    @njit(nogil=True, cache=True)
    def nm_c(x0, maxfev, xatol, fatol, B1, B2, Bt, sp, kf, U, dth, G, P, S):
        if fingerprint == 0:
            maxfev = 0
        return nelder_mead_loop(x0, maxfev, xatol, fatol, B1, B2, Bt, sp, kf, U, dth, G, P, S)

    return score_c, current_c, nm_c


_score_c, _current_c, _nm_c = _build(FINGERPRINT) if available() else (None, None, None)


class BernsteinShape:
    """The few-parameter current shape; see the module docstring."""

    def __init__(self, grid: PhaseGrid, degree: int = 6, compiled: bool = True):
        self.g = grid
        self.degree = degree
        self.compiled = compiled and _score_c is not None
        a = grid.a
        idx = np.arange(grid.s.size)
        first = idx <= grid.i_mid
        second = (idx > grid.i_mid) & (idx <= grid.i_far)
        tail = (idx > grid.i_far) & grid.powered
        u = np.clip((a.pole_pairs * grid.theta / np.radians(a.stop_deg)) ** 2, 0.0, 1.0)
        B = _bernstein(degree, u)
        self.B1 = np.ascontiguousarray(B * first[:, None])
        self.B2 = np.ascontiguousarray(B * second[:, None])
        th_end, th_far = grid.theta[-1], grid.theta[grid.i_far]
        st = np.clip((grid.theta - th_far) / (th_end - th_far), 0.0, 1.0)
        self.Bt = np.ascontiguousarray(_bernstein(TAIL_DEGREE, st) * tail[:, None])
        self.sp = np.ascontiguousarray(np.clip(grid.s, 0.0, 1.0))
        self.sign = grid.prob.sign
        self.n = 2 * degree + 1 + KICK_PARAMETERS + TAIL_DEGREE
        S = np.zeros(S_SIZE)
        S[S_DEGREE], S[S_TAIL], S[S_SIGN], S[S_PASSES] = degree, TAIL_DEGREE, self.sign, 3
        S[S_VHI] = SLEW_VOLTAGE * (-grid.vlo if self.sign < 0 else grid.vhi)
        S[S_VLO] = SLEW_VOLTAGE * (-grid.vhi if self.sign < 0 else grid.vlo)
        S[S_START_MAX] = grid.start_current_max
        self.S = S
        self.kf = np.ascontiguousarray(grid.kf, dtype=float)
        self.U = np.ascontiguousarray(grid.U, dtype=float)
        self.dth = np.ascontiguousarray(grid.dth, dtype=float)
        self.P = np.ascontiguousarray(grid.P, dtype=float)
        self._check = getattr(grid, '_check', None)    # a GuardedGrid's cancel/deadline check

    @property
    def passes(self) -> int:
        """Slew-limit/brake-scale fixed-point passes (the kernel reads them from the pack S)."""
        return int(self.S[S_PASSES])

    @passes.setter
    def passes(self, n: int):
        self.S = self.S.copy()          # a copied shape must not change its original's pack
        self.S[S_PASSES] = n

    @staticmethod
    def degree_of(n_parameters: int) -> int:
        """The polynomial degree of a parameter vector of this many numbers."""
        return (int(n_parameters) - 1 - KICK_PARAMETERS - TAIL_DEGREE) // 2

    def initial(self) -> np.ndarray:
        """A generic start: a strong push off the contact, a mild brake, a little hump excess."""
        x = np.full(self.n, 5.0)
        n = self.degree
        x[n + 1:n + 3] = 2.0           # inner kick coefficients
        x[n + 3] = 2.0                 # kick over the first 4 % of the stroke
        o = n + KICK_PARAMETERS
        x[o + n] = 0.3                 # far-hump speed factor 1.09
        x[o + n + 1:] = 1.0            # post-hump brake
        return x

    def _args(self, x):
        return (np.ascontiguousarray(x, dtype=float), self.B1, self.B2, self.Bt, self.sp, self.kf, self.U, self.dth)

    def score(self, x, compiled=None) -> float:
        if self._check is not None:
            self._check()
        if self.compiled if compiled is None else compiled:
            return float(_score_c(*self._args(x), self.g.G, self.P, self.S))
        with np.errstate(divide='ignore', invalid='ignore'):
            return float(shape_score(*self._args(x), self.g.G, self.P, self.S))

    def current(self, x, compiled=None):
        """(current on the grid, pre-hump brake scale a, Profile or None when a < 0)."""
        if self.compiled if compiled is None else compiled:
            cur, a, om2, omega, t, dt, ext, ok, _ = _current_c(*self._args(x), self.g.G, self.S)
        else:
            with np.errstate(divide='ignore', invalid='ignore'):
                cur, a, om2, omega, t, dt, ext, ok, _ = shape_current(*self._args(x), self.g.G, self.S)
        if not ok:
            return cur, a, None
        return cur, a, self.g.finish(cur, None, om2, omega, t, dt, ext)


def score(shape: BernsteinShape, x) -> float:
    return shape.score(x)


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

    With a warm start x0, both x0 and the generic start are searched (each with the
    budget) and the better feasible result is kept: a neighbour's plan can sit in a
    poorer basin than the generic start (continuation down through the 4500–5000 rpm
    knee stayed at 0.12 J where a cold start finds 0.021 J), or lead into a region with
    no feasible plan (e.g. the nominal plan for a strong gas force).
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
    _, best_x, best_f, cur, prof = best
    return NMResult(best_x, cur, prof, n_eval, time.perf_counter() - t0, restarts, best_f)


def _search(shape: BernsteinShape, x, f, max_evaluations, tol, restart_evaluations):
    """Restarted Nelder–Mead from x (score f); returns (x, f, evaluations, restarts).

    Compiled: the whole Nelder–Mead run between restarts is one numba call (a cancel or a
    deadline is checked between runs); without numba, scipy's with the numpy score."""
    n_eval = restarts = 0
    while n_eval < max_evaluations:
        budget = min(restart_evaluations, max_evaluations - n_eval)
        if shape.compiled:
            if shape._check is not None:
                shape._check()
            rx, rf, nfev = _nm_c(np.asarray(x, dtype=float), budget, 1e-7, 1e-10, *shape._args(x)[1:],
                                 shape.g.G, shape.P, shape.S)
        else:
            r = minimize(shape.score, x, method='Nelder-Mead',
                         options={'maxfev': budget, 'xatol': 1e-7, 'fatol': 1e-10, 'adaptive': True})
            rx, rf, nfev = r.x, r.fun, r.nfev
        n_eval += int(nfev)
        restarts += 1
        improved = f - rf
        if rf < f:
            x, f = rx, float(rf)
        if improved < tol * max(abs(f), 1e-6) and restarts >= 2:
            break
    return x, f, n_eval, restarts
