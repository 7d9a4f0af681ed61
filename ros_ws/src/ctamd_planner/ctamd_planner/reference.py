"""Reference optimum: direct transcription of the SAME phase-plane problem.

Decision variables: the current at M nodes (default 80, a subset of the
evaluation grid, so the piecewise-linear current is represented exactly and
the voltage check sees its true slopes), pinned to zero at the far hump.
Solved with scipy SLSQP (the default, no extra dependency) with ANALYTIC
gradients of the loss, the 5–95 % and total times, ω² at every node (the valve
must not stop), the hump-crossing energy (an exact linear equality) and the
one-sided terminal voltage at every node; the current limit and the one sign
are variable bounds.  With a gas force the external torque depends on time,
and time on the path: its sensitivity enters the gradients through a forward
recursion along the path (``_gas_sensitivity``); treating the gas as frozen
made SLSQP fail on every gas problem.

It solves a SUBSET of the planning problem: the current is pinned to zero from
the far hump on and the hump is crossed at exactly ``hump_velocity`` (an
equality), where the problem allows any crossing ≥ it and current up to the
contact.  Its optimum is feasible for the problem but may lie above the
problem's optimum; the yardstick is the collocation reference (collocation.py),
which solves the whole problem.

The problem is non-convex: from a naive start SLSQP finds poorer local
minima (we saw 0.70 J at 6000 rpm against 0.51 J).  So the reference is run
from several starts — the Nelder–Mead solution projected on the nodes, and a
generic profile — and the best feasible result is kept.  With 8× more degrees
of freedom than the Nelder–Mead shape, it bounds what the shape can reach.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .phase_plane import PhaseGrid, Profile


@dataclass
class ReferenceResult:
    current: np.ndarray
    profile: Profile
    evaluations: int
    wall_time: float
    success: bool
    message: str


class _Transcription:
    def __init__(self, g: PhaseGrid, m: int):
        self.g = g
        pw = np.arange(g.i_far + 1)            # the SLSQP transcription keeps I = 0 past the far hump
        step = max(1, int(round((pw.size - 1) / m)))
        nodes = list(pw[:-1:step])
        for special in (g.i_near, g.i_mid):
            if special not in nodes:
                nodes.append(special)
        self.nodes = np.array(sorted(nodes))          # free nodes; i_far is pinned to 0
        allk = np.append(self.nodes, g.i_far)
        n = g.theta.size
        P = np.zeros((n, self.nodes.size))
        for j in range(self.nodes.size):
            e = np.zeros(allk.size)
            e[j] = 1.0
            P[:g.i_far + 1, j] = np.interp(g.theta[:g.i_far + 1], g.theta[allk], e) if g.d > 0 else \
                np.interp(-g.theta[:g.i_far + 1], -g.theta[allk], e)
        self.P = P
        self.CW = g.cumwork(g.kf[:, None] * P)        # ∂W/∂x, n × M (W is linear in I)
        self._key = None
        self.nev = 0

    def prof(self, x):
        k = x.tobytes()
        if k != self._key:
            self.nev += 1
            cur = self.P @ x
            # with a gas force its fixed point converges from scratch: from the last
            # iterate's gas torque SLSQP's line searches failed more often
            p = self.g.evaluate(cur)
            self._p, self._key = p, k
            self._grads(p, x)
        return self._p

    def _grads(self, p: Profile, x):
        g, a = self.g, self.g.a
        om = p.omega
        if g.prob.gas_force_peak > 0:
            dwext, dom = self._gas_sensitivity(p)
        else:
            safe = np.where(om > 1e-9, om, np.inf)
            dwext, dom = 0.0, self.CW / (a.J_eq * safe)[:, None]      # ∂ω/∂x
            dom[0] = 0.0
        den = om[1:] + om[:-1]
        dt = 2.0 * np.abs(g.dth) / np.where(den > 0, den, np.inf)
        ddt = -(dt / np.where(den > 0, den, np.inf))[:, None] * (dom[1:] + dom[:-1])
        I = p.current
        i2 = I ** 2
        avg = 0.5 * (i2[1:] + i2[:-1])
        dI = self.P
        self.gloss = a.R * (avg @ ddt + ((I[1:] * dt) @ dI[1:] + (I[:-1] * dt) @ dI[:-1]))
        self.g595 = ddt[min(g.i5, g.i95):max(g.i5, g.i95)].sum(axis=0)
        self.gtot = ddt.sum(axis=0)
        self.gom2 = (2.0 / a.J_eq) * (self.CW + dwext)
        slope = np.diff(I) / g.dth
        dslope = (dI[1:] - dI[:-1]) / g.dth[:, None]
        thd = g.d * om
        dthd = g.d * dom
        # v_r[k] = R I_k + kf_k θ̇_k + L slope_k θ̇_k ; v_l[k] = R I_{k+1} + (kf_{k+1} + L slope_k) θ̇_{k+1}
        self.gvr = a.R * dI[:-1] + (g.kf[:-1] + a.L * slope)[:, None] * dthd[:-1] + a.L * thd[:-1, None] * dslope
        self.gvl = a.R * dI[1:] + (g.kf[1:] + a.L * slope)[:, None] * dthd[1:] + a.L * thd[1:, None] * dslope
        _, self.vr, self.vl = g.voltages(I, thd, slope)

    def _gas_sensitivity(self, p: Profile):
        """(∂W_gas/∂x, ∂ω/∂x) along the path, with the gas torque's time dependence.

        The gas torque at node k depends on t_k, t_k on ω up to k, and ω_k on the
        gas work up to k: a causal recursion, implicit only in ω_k itself
        (a scalar factor), swept once from the start:
            ∂t_k = ∂t_{k−1} − c_k·(∂ω_{k−1} + ∂ω_k),  c_k = dt_k/(ω_{k−1} + ω_k)
            ∂ext_k = −(ext_k/τ)·∂t_k,  ∂W_k = ∂W_{k−1} + ½Δθ_k·(∂ext_{k−1} + ∂ext_k)
            ∂ω_k = (∂W_el,k + ∂W_k)/(J·ω_k)
        """
        g = self.g
        om, ext = p.omega, p.ext_torque
        e = -ext / g.prob.gas_force_decay                  # ∂ext/∂t
        n, m = self.CW.shape
        dw, dom = np.zeros((n, m)), np.zeros((n, m))
        dt_k, dext_k = np.zeros(m), np.zeros(m)
        for k in range(1, n):
            if om[k] <= 1e-9:                              # stalled: no sensitivity past here
                break
            den = om[k - 1] + om[k]
            c = 2.0 * abs(g.dth[k - 1]) / den ** 2
            h = 0.5 * g.dth[k - 1]
            q = 1.0 / (g.a.J_eq * om[k])
            base = dt_k - c * dom[k - 1]
            dom[k] = q * (self.CW[k] + dw[k - 1] + h * dext_k + h * e[k] * base) / (1.0 + q * h * e[k] * c)
            dt_k = base - c * dom[k]
            d_new = e[k] * dt_k
            dw[k] = dw[k - 1] + h * (dext_k + d_new)
            dext_k = d_new
        return dw, dom

    # -- SLSQP callbacks -------------------------------------------------------
    def f(self, x):
        p = self.prof(x)
        return p.loss if np.isfinite(p.loss) else 1e3

    def df(self, x):
        self.prof(x)
        return self.gloss

    def ineq(self, x):
        g = self.g
        p = self.prof(x)
        ref = g.omega_far ** 2
        return np.concatenate([
            [1.0 - p.t_5_95 / g.t595_lim, 1.0 - p.duration / g.total_lim],
            (p.omega2[1:g.i_far + 1] - 0.05 * ref) / ref,
            (g.vhi - self.vr) / g.vbus, (self.vr - g.vlo) / g.vbus,
            (g.vhi - self.vl) / g.vbus, (self.vl - g.vlo) / g.vbus])

    def dineq(self, x):
        g = self.g
        self.prof(x)
        ref = g.omega_far ** 2
        # g595 is the gradient of t[max(i5, i95)] − t[min(i5, i95)], which is the positive
        # 5–95 % time in both directions: no direction sign (a −1 for closing had SLSQP
        # push the binding 5–95 % time the wrong way; it never converged at 4000–6000 rpm)
        return np.vstack([
            -self.g595[None] / g.t595_lim, -self.gtot[None] / g.total_lim,
            self.gom2[1:g.i_far + 1] / ref,
            -self.gvr / g.vbus, self.gvr / g.vbus, -self.gvl / g.vbus, self.gvl / g.vbus])

    def eq(self, x):
        g = self.g
        p = self.prof(x)
        ref = g.omega_far ** 2
        return np.array([(p.omega2[g.i_far] - ref) / ref])

    def deq(self, x):
        g = self.g
        self.prof(x)
        return self.gom2[g.i_far][None] / g.omega_far ** 2


def reference_optimum(grid: PhaseGrid, starts=(), m: int = 80, max_iter: int = 300) -> ReferenceResult:
    """Solve the transcription from each start current (grid arrays) and keep the best feasible."""
    t0 = time.perf_counter()
    tr = _Transcription(grid, m)
    g = grid
    sign = g.prob.sign
    lo, hi = (-g.imax, 0.0) if sign < 0 else (0.0, g.imax)
    bounds = [(lo, hi)] * tr.nodes.size
    i0 = g.start_current_max
    bounds[0] = (-i0, 0.0) if sign < 0 else (0.0, i0)
    generic = np.where(g.s[tr.nodes] < g.s_mid, 40.0, 20.0) * sign
    generic[0] = 0.9 * i0 * sign
    best = None
    msgs = []
    for st in list(starts) + [None]:
        x0 = generic if st is None else np.clip(np.asarray(st)[tr.nodes], lo, hi)
        cons = [{'type': 'eq', 'fun': tr.eq, 'jac': tr.deq},
                {'type': 'ineq', 'fun': tr.ineq, 'jac': tr.dineq}]
        r = minimize(tr.f, x0, jac=tr.df, method='SLSQP', bounds=bounds, constraints=cons,
                     options={'maxiter': max_iter, 'ftol': 1e-12})
        p = g.evaluate(tr.P @ r.x)
        ok = p.feasible and abs(p.hump_velocity / g.prob.hump_velocity - 1) < 1e-4
        msgs.append(f'{r.message} ({r.nit} it, loss {p.loss:.5g} J, feasible {ok})')
        if ok and (best is None or p.loss < best[1].loss):
            best = (tr.P @ r.x, p)
        if st is not None and ok:
            # a good warm start is usually enough; the generic start is the fallback
            break
    if best is None:
        return ReferenceResult(tr.P @ r.x, p, tr.nev, time.perf_counter() - t0, False, '; '.join(msgs))
    return ReferenceResult(best[0], best[1], tr.nev, time.perf_counter() - t0, True, '; '.join(msgs))
