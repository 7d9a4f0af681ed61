"""The yardstick optimum: direct collocation of the SAME discrete problem, CasADi + IPOPT.

Decision variables, on every node k of the problem's PhaseGrid (nothing
interpolated, nothing pinned but what the problem pins):

    I_k     coil current (A)
    ŵ_k     ω_k/ω_far, the path speed (≥ a small floor after the start: no stall)
    t̂_k     t_k/T, time from leaving the contact (T: the margined total-time limit)
    Ŵ_k     electrical work / E,  E = ½·J_eq·ω_far²
    Ĝ_k     gas work / E (only with a gas force)

and the equations are PhaseGrid's, as constraints (all sparse, banded):

    Ŵ_{k+1} = Ŵ_k + ½·(k_f,k·I_k + k_f,k+1·I_{k+1})·Δθ_k / E          trapezoid work (cumwork)
    ŵ_k²    = (U_0 − U_k)/E + Ŵ_k + Ĝ_k                                 energy balance (omega2_of)
    (t̂_{k+1} − t̂_k)·(ŵ_k + ŵ_{k+1}) = 2·|Δθ_k|/(T·ω_far)               dt = 2|Δθ|/(ω_i + ω_{i+1}) (times)
    Ĝ_{k+1} = Ĝ_k + ½·(g_k + g_{k+1})·Δθ_k / E,  g_k = PhaseGrid.ext_torque(t_k)   gas torque at the node's time
    v_r, v_l (PhaseGrid.voltages' one-sided coil voltages, ctamd_model.equations.coil_voltage) in the bus bounds
    |I| ≤ current limit, |I_0| ≤ start-current cap, one sign on a unipolar drive, I = 0 at the contact
    ŵ_far ≥ 1 (hump inequality), landing velocity at the contact ≤ the limit,
    t_95 − t_5 (or t_5 − t_95 closing) ≤ margined 5–95 % limit, t_end ≤ margined total limit

    minimise Σ ohmic_increment(R, t_{k+1} − t_k, I_k, I_{k+1})

The gas torque's time dependence is just these constraints: no fixed point.  The
model functions are called with CasADi symbols where they accept them
(ctamd_model.ohmic_increment, equations.coil_voltage via PhaseGrid.voltages'
formula, PhaseGrid.ext_torque with casadi's exp); the landing velocity
(ctamd_model.landing_velocity, numpy only) is linear in ω, so its limit becomes a
bound ω_end ≤ limit / landing_velocity(1 rad/s).

IPOPT (MUMPS, shipped in the casadi wheel) solves it from each start — a
given current (e.g. Nelder–Mead's) with the states of its own evaluation, and a
generic profile — and the best result whose current PhaseGrid.evaluate finds
FEASIBLE is kept; its loss is the evaluated one.  The problem is non-convex;
with every node free it bounds what any parametrisation on this grid can reach.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ctamd_model import landing_velocity, ohmic_increment

from .phase_plane import PhaseGrid, Profile

OMEGA_FLOOR = 1e-3       # ŵ after the start: the valve never stops (PhaseGrid calls ω² ≤ 0 a stall)


@dataclass
class CollocationResult:
    current: np.ndarray
    profile: Profile | None
    wall_time: float
    success: bool
    message: str
    iterations: int = 0
    solves: int = 0


class Collocation:
    """The NLP of one PhaseGrid, built once; :meth:`solve` runs IPOPT from a start current."""

    def __init__(self, g: PhaseGrid):
        self.g = g
        a, p = g.a, g.prob
        n = g.theta.size
        self.n = n
        self.gas = p.gas_force_peak > 0
        self.T = g.total_lim
        self.E = 0.5 * a.J_eq * g.omega_far ** 2
        wf = g.omega_far
        I = ca.MX.sym('I', n)
        w = ca.MX.sym('w', n)
        ts = ca.MX.sym('t', n)
        W = ca.MX.sym('W', n)
        parts = [I, w, ts, W]
        if self.gas:
            G = ca.MX.sym('G', n)
            parts.append(G)
        x = ca.vertcat(*parts)
        dth = g.dth
        kf, U = g.kf, g.U
        lo, hi = [], []

        def add(expr, lb, ub):
            cons.append(expr)
            m = expr.numel()
            lo.append(np.broadcast_to(lb, (m,)))
            hi.append(np.broadcast_to(ub, (m,)))

        cons = []
        kI = kf * I
        add(W[1:] - W[:-1] - 0.5 * (kI[1:] + kI[:-1]) * dth / self.E, 0.0, 0.0)
        add(w[1:] ** 2 - ((U[0] - U[1:]) / self.E + W[1:] + (G[1:] if self.gas else 0.0)), 0.0, 0.0)
        add((ts[1:] - ts[:-1]) * (w[1:] + w[:-1]) - 2.0 * np.abs(dth) / (self.T * wf), 0.0, 0.0)
        if self.gas:
            ext = g.ext_torque(ts * self.T, exp=ca.exp)
            add(G[1:] - G[:-1] - 0.5 * (ext[1:] + ext[:-1]) * dth / self.E, 0.0, 0.0)
        # one-sided coil voltages of the piecewise-linear current (PhaseGrid.voltages)
        thdot = g.d * wf * w
        slope = (I[1:] - I[:-1]) / dth
        _base, v_r, v_l = g.voltages(I, thdot, slope)
        add(v_r / g.vbus, g.vlo / g.vbus, g.vhi / g.vbus)
        add(v_l / g.vbus, g.vlo / g.vbus, g.vhi / g.vbus)
        i_a, i_b = min(g.i5, g.i95), max(g.i5, g.i95)
        add(ts[i_b] - ts[i_a], -np.inf, g.t595_lim / self.T)
        dt = (ts[1:] - ts[:-1]) * self.T
        loss = ca.sum1(ohmic_increment(a.R, dt, I[:-1], I[1:]))
        self.nlp = {'x': x, 'f': loss, 'g': ca.vertcat(*cons)}
        self.lbg, self.ubg = np.concatenate(lo), np.concatenate(hi)
        # variable bounds: current limit, start cap, one sign, zero at the contact, no stall,
        # hump crossing, landing limit, time from 0 to the total limit
        inf = np.inf
        ilo, ihi = np.full(n, -g.imax), np.full(n, g.imax)
        ilo[0], ihi[0] = -g.start_current_max, g.start_current_max
        if p.suite.drive.unipolar:
            if p.sign < 0:
                ihi[:] = 0.0
            else:
                ilo[:] = 0.0
        ilo[-1] = ihi[-1] = 0.0
        wlo, whi = np.full(n, OMEGA_FLOOR), np.full(n, inf)
        wlo[0] = whi[0] = 0.0
        wlo[g.i_far] = 1.0
        whi[-1] = g.landing_max / float(landing_velocity(a, 1.0)) / wf
        tlo, thi = np.zeros(n), np.full(n, 1.0)
        thi[0] = 0.0
        Wlo, Whi = np.full(n, -inf), np.full(n, inf)
        Wlo[0] = Whi[0] = 0.0
        los, his = [ilo, wlo, tlo, Wlo], [ihi, whi, thi, Whi]
        if self.gas:
            los.append(Wlo.copy())
            his.append(Whi.copy())
        self.lbx, self.ubx = np.concatenate(los), np.concatenate(his)
        self.solver = None

    def initial(self, current) -> np.ndarray:
        """The NLP point of a current: its states from PhaseGrid.evaluate (clipped into the bounds)."""
        g = self.g
        cur = np.clip(np.asarray(current, dtype=float), self.lbx[:self.n], self.ubx[:self.n])
        prof = g.evaluate(cur)
        w = np.maximum(prof.omega / g.omega_far, OMEGA_FLOOR)
        w[0] = 0.0
        t = prof.t.copy()
        bad = ~np.isfinite(t)
        if bad.any():       # stalled: continue the time at the floor speed
            t[bad] = np.linspace(t[~bad][-1], 2 * self.T, int(bad.sum()) + 1)[1:]
        parts = [cur, w, np.minimum(t / self.T, 1.0), g.cumwork(g.kf * cur) / self.E]
        if self.gas:
            parts.append(g.cumwork(prof.ext_torque) / self.E)
        return np.concatenate(parts)

    def generic(self) -> np.ndarray:
        """A start current: a push to mid-stroke, a brake to the far hump, none after."""
        g = self.g
        sign = g.prob.sign
        cur = np.where(g.s < g.s_mid, 40.0, 20.0) * sign
        cur[g.i_far:] = 0.0
        cur[0] = 0.9 * g.start_current_max * sign
        return np.clip(cur, -g.imax, g.imax)

    def solve(self, x0):
        """(current, IPOPT status, iterations) from the NLP point x0."""
        r = self.solver(x0=x0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        return np.array(r['x']).ravel()[:self.n], st.get('return_status', '?'), int(st.get('iter_count', 0))


def collocation_optimum(grid: PhaseGrid, starts=(), time_limit: float = 120.0, max_iter: int = 1000,
                        generic: bool = True) -> CollocationResult:
    """Solve the collocation NLP from each start current (grid arrays; plus the generic start
    if ``generic``) and keep the best whose PhaseGrid evaluation is feasible.  ``time_limit``
    bounds the whole call (each IPOPT run gets what is left)."""
    t0 = time.perf_counter()
    col = Collocation(grid)
    inits = [col.initial(s) for s in starts]
    if generic or not inits:
        inits.append(col.initial(col.generic()))
    best, last, msgs, iters = None, None, [], 0
    for x0 in inits:
        left = time_limit - (time.perf_counter() - t0)
        if left <= 0:
            msgs.append('time limit')
            break
        col.solver = ca.nlpsol('collocation', 'ipopt', col.nlp, _opts(max_iter, left))
        cur, status, it = col.solve(x0)
        iters += it
        prof = grid.evaluate(cur)
        ok = prof.feasible
        msgs.append(f'{status} ({it} it, loss {prof.loss:.6g} J, feasible {ok})')
        last = (cur, prof)
        if ok and (best is None or prof.loss < best[1].loss):
            best = (cur, prof)
    wall = time.perf_counter() - t0
    if best is None:
        cur, prof = last if last is not None else (None, None)
        return CollocationResult(cur, prof, wall, False, '; '.join(msgs), iters, len(msgs))
    return CollocationResult(best[0], best[1], wall, True, '; '.join(msgs), iters, len(msgs))


def _opts(max_iter, time_limit):
    return {'print_time': False, 'ipopt.print_level': 0, 'ipopt.sb': 'yes',
            'ipopt.max_iter': int(max_iter), 'ipopt.tol': 1e-10, 'ipopt.constr_viol_tol': 1e-10,
            'ipopt.acceptable_tol': 1e-7, 'ipopt.mu_strategy': 'adaptive',
            'ipopt.max_wall_time': float(max(time_limit, 0.1))}
