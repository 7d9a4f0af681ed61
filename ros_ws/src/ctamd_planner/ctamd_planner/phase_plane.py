"""The valve transition in the phase plane: current as a function of POSITION.

Why the phase plane
-------------------
Parametrising the *position in time* (as the paper and the cubic baseline do)
puts the inverse model's singularity I = (J·θ̈ − T_c)/(Kt·sin θe) in the middle
of the stroke: any trajectory whose acceleration at θe = 0 differs from the
cogging's owes an infinite current, and a non-zero landing velocity breaks the
odd symmetry that would hide it.  We instead parametrise the coil current as a
smooth function of the rotor angle, I(θ), and integrate the energy balance
along the path (θ is the independent variable):

    W(θ)   = ∫ Kt·I·f_e dθ                    electrical work
    ω(θ)²  = (2/J_eq)·(U(θ0) − U(θ) + W(θ) + W_ext(θ))
    t(θ)   = ∫ dθ/ω,   step dt = 2|Δθ|/(ω_i + ω_{i+1})
    E      = ∫ R·I²/ω dθ                      ohmic loss
    V      = R·I + L·(dI/dθ)·θ̇ + Kt·f_e·θ̇

The dt step is exact where ω² is linear in θ over a step (constant
acceleration), which also handles the √ start from rest at the seat.  The
current is finite everywhere BY CONSTRUCTION: there is no mid-stroke
singularity left to handle.  Everything is vectorised numpy on a fixed grid of
angles (≈ 500 nodes), so one evaluation costs ~0.1 ms.

Conventions
-----------
``direction`` 'open' runs seat → stop (θ increasing, d = +1), 'close' runs
stop → seat (d = −1).  The valve starts at rest on its contact (t = 0 when it
leaves it; the coil is pre-charged to I(θ0) before), crosses the near cogging
hump, swings through mid-stroke, crosses the far hump at least at the planned
speed ``hump_velocity`` (so it latches robustly, docs/design.md §1.9; an inequality)
and falls on the far contact, landing at most at the landing limit there.  Past the
far hump the current may still flow (it brakes the fall); it is zero at the contact.

An external torque (the exhaust gas force at opening, F(t) = F_peak·e^(−t/τ)
opposing the motion, torque F·r) depends on time, and time on the path: it is
resolved by a fixed-point iteration on t(θ) (it contracts by ~0.3 per pass).
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ctamd_model import (LIFT_LEVELS, SuiteParams, cogging_potential, landing_velocity, lift,
                         theta_m_from_lift, torque_factor, torque_maps)
from ctamd_model import phase

from .errors import Infeasible, InvalidRequest

DIRECTIONS = ('open', 'close')
GAS_TOL = 1e-9        # N·m: the gas torque's fixed point on t(θ) is converged
GAS_PASSES = 64
VALVE_KINDS = ('intake', 'exhaust')


@dataclass(frozen=True)
class Problem:
    """One planning problem: model + drive + limits + engine speed + direction."""

    suite: SuiteParams
    rpm: float
    direction: str = 'open'
    valve_kind: str = 'intake'
    hump_velocity: float = 0.12          # m/s, planned speed over the far hump
    gas_force_peak: float = 0.0          # N, opposing opening (exhaust/open only)
    gas_force_decay: float = 5.0e-4      # s
    time_margin: float = 0.005           # plan to (1 − margin)·limit: the tracked valve's timing error under disturbance
    landing_margin: float = 0.03         # plan to land at (1 − margin)·limit: closed loop lands up to ~2 % above plan
    precharge_time: float = 2.0e-5       # s, coil pre-charge allowed while the contact still holds
    n_grid: int = 480                    # phase-plane intervals over the powered stroke

    def __post_init__(self):
        if self.direction not in DIRECTIONS:
            raise InvalidRequest(f"direction must be one of {DIRECTIONS}, got {self.direction!r}")
        if self.valve_kind not in VALVE_KINDS:
            raise InvalidRequest(f"valve_kind must be one of {VALVE_KINDS}, got {self.valve_kind!r}")
        for name in ('rpm', 'hump_velocity', 'gas_force_decay', 'precharge_time'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InvalidRequest(f'{name} must be a finite number > 0, got {v!r}')
        if not math.isfinite(self.gas_force_peak) or self.gas_force_peak < 0:
            raise InvalidRequest(f'gas_force_peak must be finite and >= 0, got {self.gas_force_peak!r}')
        if self.gas_force_peak > 0 and not (self.valve_kind == 'exhaust' and self.direction == 'open'):
            raise InvalidRequest('a gas force applies to exhaust opening only')
        if self.hump_velocity >= self.suite.limits.landing_velocity_max:
            raise InvalidRequest(f'hump_velocity {self.hump_velocity} m/s must stay below the landing '
                                 f'limit {self.suite.limits.landing_velocity_max} m/s')
        if not 0 <= self.time_margin < 0.2:
            raise InvalidRequest(f'time_margin must be in [0, 0.2), got {self.time_margin}')
        if not 0 <= self.landing_margin < 0.5:
            raise InvalidRequest(f'landing_margin must be in [0, 0.5), got {self.landing_margin}')

    # -- limits at this speed ------------------------------------------------
    @property
    def t_5_95_limit(self) -> float:
        return self.suite.limits.t_5_95(self.rpm)

    @property
    def total_time_limit(self) -> float:
        return self.suite.limits.total_time(self.rpm)

    @property
    def sign(self) -> int:
        """The current sign this actuator needs to leave its contact (−1 for the default shapes)."""
        a = self.suite.actuator
        th0 = a.theta_m_seat if self.direction == 'open' else a.theta_m_stop
        d = 1.0 if self.direction == 'open' else -1.0
        return -1 if d * float(torque_factor(a, th0)) < 0 else 1

    @property
    def voltage_bounds(self) -> tuple[float, float]:
        """(lo, hi) terminal voltage the topology can apply while current flows."""
        dr = self.suite.drive
        if dr.topology == 'single_switch':
            s = dr.current_sign
            a, b = s * dr.bus_voltage, -s * dr.clamp_voltage
            return min(a, b), max(a, b)
        return -dr.bus_voltage, dr.bus_voltage

    def replace(self, **kw) -> 'Problem':
        return dataclasses.replace(self, **kw)

    def key(self) -> dict:
        """Everything the solution depends on except the engine speed (for caches)."""
        return {'digest': self.suite.digest(), 'direction': self.direction, 'kind': self.valve_kind,
                'hump_velocity': self.hump_velocity, 'gas_force_peak': self.gas_force_peak,
                'gas_force_decay': self.gas_force_decay, 'time_margin': self.time_margin,
                'landing_margin': self.landing_margin,
                'precharge_time': self.precharge_time,
                'n_grid': self.n_grid}

    def check_drive(self):
        """Reject, by name, a drive that can never move the valve."""
        dr = self.suite.drive
        if dr.unipolar and dr.current_sign != self.sign:
            raise Infeasible('current_sign', f'the {dr.topology} carries current of sign {dr.current_sign:+d} '
                             f'but leaving the contact needs sign {self.sign:+d}')


@dataclass
class Profile:
    """A phase-plane solution evaluated on the grid (all arrays per node)."""

    theta: np.ndarray
    current: np.ndarray
    didtheta: np.ndarray
    omega2: np.ndarray
    omega: np.ndarray          # |θ̇|, rad/s
    t: np.ndarray              # s from leaving the contact
    voltage: np.ndarray
    ext_torque: np.ndarray     # N·m along +θ (gas)
    loss: float                # J
    t_5_95: float              # s
    duration: float            # s
    landing_velocity: float    # m/s
    hump_velocity: float       # m/s over the far hump
    stalled: bool              # ω² ≤ 0 somewhere after the start
    violations: dict = field(default_factory=dict)   # name → normalised excess (≤ 0 is satisfied)
    peak_voltage: float = float('nan')   # V, max |V| of the one-sided node voltages (what the bus must give)

    # An L1-penalised optimum sits ON its binding constraint: a relative excess of
    # this size is rounding (the time limits are already the margined ones).
    FEASIBILITY_TOL = 1e-6

    @property
    def feasible(self) -> bool:
        return (not self.stalled) and all(v <= self.FEASIBILITY_TOL for v in self.violations.values())

    def worst(self) -> tuple[str, float]:
        if self.stalled:
            return 'stall', float('inf')
        name = max(self.violations, key=self.violations.get)
        return name, self.violations[name]


class PhaseGrid:
    """Angle grid, torque maps and limits of one problem, precomputed."""

    TAIL_INTERVALS = 8

    def __init__(self, prob: Problem):
        self.prob = prob
        a = prob.suite.actuator
        self.a = a
        opening = prob.direction == 'open'
        self.d = 1.0 if opening else -1.0
        pp = a.pole_pairs
        hump = math.radians(a.hump_e_deg) / pp
        th_seat, th_stop = a.theta_m_seat, a.theta_m_stop
        th_start, th_end = (th_seat, th_stop) if opening else (th_stop, th_seat)
        th_near, th_far = -self.d * hump, self.d * hump
        fl = a.full_lift
        # the 5 % and 95 % lift angles are grid nodes: the 5–95 % time is exact on the path
        th5, th95 = (float(theta_m_from_lift(a, f * fl)) for f in LIFT_LEVELS)
        mid = 0.0
        pts = [th_start, th_near, th5, mid, th95, th_far] if opening else \
              [th_start, th_near, th95, mid, th5, th_far]
        # piecewise-uniform powered grid with the special angles as exact nodes
        dens = [4.0, 1.0, 1.0, 1.0, 2.0]   # the start from rest and the final ramp-down need resolution
        total = sum(w * abs(p1 - p0) for w, p0, p1 in zip(dens, pts[:-1], pts[1:]))
        nodes = [np.array([th_start])]
        for w, p0, p1 in zip(dens, pts[:-1], pts[1:]):
            n = max(2, int(round(prob.n_grid * w * abs(p1 - p0) / total)))
            u = np.linspace(0.0, 1.0, n + 1)[1:]
            nodes.append(p0 + (p1 - p0) * u)
        self.i_far = sum(len(x) for x in nodes) - 1
        # past the far hump the current may brake the fall onto the contact: resolved like the ramp-down
        n_tail = max(self.TAIL_INTERVALS, int(round(prob.n_grid * dens[-1] * abs(th_end - th_far) / total)))
        nodes.append(np.linspace(th_far, th_end, n_tail + 1)[1:])
        self.theta = np.concatenate(nodes)
        th = self.theta
        self.i_mid = int(np.argmin(np.abs(th - mid)))
        self.i5 = int(np.argmin(np.abs(th - th5)))
        self.i95 = int(np.argmin(np.abs(th - th95)))
        self.i_near = int(np.argmin(np.abs(th - th_near)))
        self.dth = np.diff(th)                          # signed
        self.kf = torque_factor(a, th)                  # Kt·f_e
        self.P = torque_maps(a).Pv                      # the model's parameter pack
        self.U = cogging_potential(a, th)
        self.lift = lift(a, th)
        # normalised progress along the powered stroke, 0 at the start, 1 at the far hump
        self.s = np.clip((th - th_start) / (th_far - th_start), 0.0, None)
        self.s_mid = float(self.s[self.i_mid])
        # current may flow everywhere but at the contact the valve lands on (it lands unpowered)
        self.powered = np.arange(th.size) < th.size - 1
        self.omega_far = prob.hump_velocity / a.r
        self._set_time_limits(prob)
        self.vlo, self.vhi = prob.voltage_bounds
        self.vbus = prob.suite.drive.bus_voltage
        self.imax = prob.suite.drive.current_limit
        self.landing_max = prob.suite.limits.landing_velocity_max * (1.0 - prob.landing_margin)
        # The contact carries the cogging torque and, at exhaust opening, the gas
        # force pressing the valve on its seat (docs/design.md §1.11): the coil current can
        # build up until the motor torque exceeds both.
        hold = abs(float(a.Kc * a.cogging_shape(pp * th_start))) + prob.gas_force_peak * a.r
        self.breakaway = hold / abs(float(self.kf[0]))
        # The coil must be energised before the valve can leave its contact.  While the
        # current is below the breakaway value the contact holds the valve; above it the
        # valve moves, so the current at the start may exceed breakaway only by what the
        # bus can add in ``precharge_time`` (during which the valve moves negligibly).
        # The rise beyond that is limited by the voltage check like everywhere else.
        self.start_current_max = self.breakaway + prob.suite.drive.bus_voltage * prob.precharge_time / a.L
        self.G = self.pack()

    def _set_time_limits(self, prob: Problem):
        """The only fields that depend on the engine speed (with the problem itself)."""
        self.prob = prob
        self.t595_lim = prob.t_5_95_limit * (1.0 - prob.time_margin)
        self.total_lim = prob.total_time_limit * (1.0 - prob.time_margin)

    def at_speed(self, prob: Problem) -> 'PhaseGrid':
        """This grid for ``prob``, the same problem at another engine speed, without building it again
        (the angles, torque maps and bounds do not depend on the speed)."""
        g = copy.copy(self)
        g._set_time_limits(prob)
        g.G = g.pack()
        return g

    def pack(self) -> np.ndarray:
        """The float pack ctamd_model.phase reads (indices and limits of this grid)."""
        G = np.zeros(phase.G_SIZE)
        p, a = self.prob, self.a
        G[phase.G_D] = self.d
        G[phase.G_I5], G[phase.G_I95], G[phase.G_IFAR] = self.i5, self.i95, self.i_far
        G[phase.G_T595], G[phase.G_TOTAL] = self.t595_lim, self.total_lim
        G[phase.G_VLAND], G[phase.G_IMAX], G[phase.G_ISTART] = self.landing_max, self.imax, self.start_current_max
        G[phase.G_VLO], G[phase.G_VHI], G[phase.G_VBUS] = self.vlo, self.vhi, self.vbus
        G[phase.G_VHUMP], G[phase.G_R_ARM] = p.hump_velocity, a.r
        G[phase.G_SIGN], G[phase.G_UNIPOLAR] = p.sign, float(p.suite.drive.unipolar)
        G[phase.G_INV_J2], G[phase.G_J], G[phase.G_L], G[phase.G_RES] = 2.0 / a.J_eq, a.J_eq, a.L, a.R
        G[phase.G_GAS], G[phase.G_INV_TAU] = p.gas_force_peak * a.r, 1.0 / p.gas_force_decay
        return G

    # -- external torque ---------------------------------------------------
    def ext_torque(self, t, exp=np.exp):
        """The gas torque at times t (exp: casadi's for symbols, the same line)."""
        if self.prob.gas_force_peak <= 0:
            return np.zeros_like(self.theta)
        if exp is np.exp:
            return phase.gas_torque(np.asarray(t, dtype=float), self.G)
        return -self.G[phase.G_GAS] * exp(-t * self.G[phase.G_INV_TAU])

    def cumwork(self, torque):
        """∫ torque dθ from the start, trapezoid on the grid (signed path); columns of a 2-D torque."""
        torque = np.asarray(torque, dtype=float)
        if torque.ndim == 1:
            return phase.cumwork(torque, self.dth)
        flat = torque.reshape(torque.shape[0], -1)
        w = np.stack([phase.cumwork(np.ascontiguousarray(c), self.dth) for c in flat.T], axis=1)
        return w.reshape(torque.shape)

    def times(self, omega):
        with np.errstate(divide='ignore'):
            return phase.times(omega, self.dth)

    # -- evaluation --------------------------------------------------------
    def motion(self, current, ext):
        """(ω², |ω|, t, dt) along the path for a current and an external torque on the grid."""
        with np.errstate(divide='ignore'):
            return phase.motion(np.asarray(current, dtype=float), np.asarray(ext, dtype=float),
                                self.kf, self.U, self.dth, self.G)

    def evaluate(self, current, didtheta=None, ext=None) -> Profile:
        """Integrate a current on the grid into a Profile.

        ``ext`` is an optional external-torque array from a previous pass (the
        gas fixed point); None computes it by iterating here.
        """
        current = np.asarray(current, dtype=float)
        if ext is None:
            # from the full gas force everywhere the iteration contracts by ~0.3 per
            # pass (it may stall the valve on the way): ~20 passes reach 1e-9 N·m
            ext = self.ext_torque(np.zeros_like(self.theta))
            iters = GAS_PASSES if self.prob.gas_force_peak > 0 else 1
        else:
            iters = 1
        for _ in range(iters):
            om2, omega, t, dt = self.motion(current, ext)
            if self.prob.gas_force_peak <= 0:
                break
            # a stalled pass is no verdict: t = ∞ past the stall only drops the
            # (decayed) gas there, and the next pass may well cross the hump
            new = self.ext_torque(t)
            if np.max(np.abs(new - ext)) < GAS_TOL:
                ext = new
                break
            ext = new
        else:
            if self.prob.gas_force_peak > 0:
                # the vectorised fixed point did not converge (a slow breakaway near the seat,
                # where its gain exceeds 1, or a stall it cannot leave): march it node by node
                ext = self.march_gas(current)
                om2, omega, t, dt = self.motion(current, ext)
        return self.finish(current, didtheta, om2, omega, t, dt, ext)

    def march_gas(self, current):
        """The gas torque on the grid solved node by node along the path (causal, unique).

        At node k+1 the time τ solves τ = t_k + 2|Δθ|/(ω_k + ω(τ)), where ω(τ) comes from the
        energy balance with the gas torque at τ; the gas decays with τ, so ω grows with it and
        the residual is increasing: one root, bracketed by the speeds with the gas of t_k and
        with none (brentq).  A node no time makes reachable is a stall (the gas stays ∞-decayed
        beyond, as in the vectorised pass)."""
        from scipy.optimize import brentq
        p = self.prob
        n = self.theta.size
        base = phase.omega2(self.U, self.cumwork(self.kf * current), 0.0, self.G)
        c = 1.0 / self.a.J_eq
        ext = np.zeros(n)
        ext[0] = float(self.ext_torque(np.zeros(1))[0]) if n else 0.0
        gas = lambda tau: -p.gas_force_peak * math.exp(-tau / p.gas_force_decay) * self.a.r   # noqa: E731
        wg, tk, om_k = 0.0, 0.0, 0.0
        for k in range(n - 1):
            h = 0.5 * self.dth[k]
            ds = 2.0 * abs(self.dth[k])

            def omega_at(tau):
                return math.sqrt(max(base[k + 1] + 2.0 * c * (wg + h * (ext[k] + gas(tau))), 0.0))

            def resid(tau):
                den = om_k + omega_at(tau)
                return tau - tk - (ds / den if den > 0 else 1e300)

            hi_om = omega_at(math.inf)
            if om_k + hi_om <= 0:
                return ext            # stalled: nothing past here is reached (zero gas, t = ∞)
            lo = tk + ds / (om_k + hi_om)
            den = om_k + omega_at(tk)
            hi = tk + ds / den if den > 0 else lo
            step = max(hi - lo, ds / (om_k + hi_om))
            while resid(hi) < 0:
                hi += step
                step *= 2.0
            tau = brentq(resid, lo, hi, xtol=1e-16, rtol=1e-15) if resid(lo) < 0 else lo
            om_k = omega_at(tau)
            ext[k + 1] = gas(tau)
            wg += h * (ext[k] + ext[k + 1])
            tk = tau
        return ext

    def finish(self, current, didtheta, om2, omega, t, dt, ext) -> Profile:
        a = self.a
        stalled = bool(np.any(om2[1:] <= 0.0)) or not np.isfinite(t[-1])
        slope = np.diff(current) / self.dth             # piecewise-linear current between nodes
        if didtheta is None:
            didtheta = self.node_slope(slope)
        thdot = self.d * omega
        base, v_r, v_l = self.voltages(current, thdot, slope)
        volt = base + a.L * didtheta * thdot
        vmax = max(float(np.max(v_r)), float(np.max(v_l)))
        vmin = min(float(np.min(v_r)), float(np.min(v_l)))
        v_peak = max(vmax, -vmin)                       # the one-sided voltages: a kink cannot hide
        with np.errstate(invalid='ignore'):
            loss = float(phase.loss(current, dt, self.G)) if not stalled else float('inf')
        with np.errstate(invalid='ignore'):      # a stall: ∞ − ∞ times
            v = phase.violations(current, omega, t, v_r, v_l, self.G)
            t595 = float(t[self.i95] - t[self.i5]) * self.d
        names = phase.VIOLATIONS if self.prob.suite.drive.unipolar else phase.VIOLATIONS[:-1]
        viol = {k: float(v[i]) for i, k in enumerate(names)}
        return Profile(self.theta, current, didtheta, om2, omega, t, volt, ext, loss, t595, float(t[-1]),
                       float(landing_velocity(a, omega[-1])), float(a.r * omega[self.i_far]), stalled, viol, v_peak)

    @staticmethod
    def node_slope(slope):
        """dI/dθ at the nodes of the piecewise-linear current: the mean of its two one-sided
        slopes (one-sided at the ends).  Not a central difference of the node values, which
        on a non-uniform grid weights the neighbours by distance and flattens a kink."""
        s = np.empty(slope.size + 1)
        s[0], s[-1] = slope[0], slope[-1]
        s[1:-1] = 0.5 * (slope[:-1] + slope[1:])
        return s

    def voltages(self, current, thdot, slope=None):
        """The coil voltage R·I + k_f·θ̇ at the nodes without its inductive part, and with the
        one-sided L·(dI/dθ)·θ̇ of the piecewise-linear current to the right (v_r, intervals'
        starts) and to the left (v_l, their ends): the voltage check uses both, so a kink (or a
        steep ramp between two nodes) cannot hide from it.  ``slope``: the current's per
        interval (None: from ``current``)."""
        if slope is None:
            current = np.asarray(current, dtype=float)
            slope = np.diff(current) / self.dth
        return phase.voltages(current, thdot, slope, self.kf, self.G, self.P)



MIRROR_TOL = 1e-12    # relative: the closing grid is the opening one mirrored to rounding


def mirror_opening(prob: Problem) -> Problem | None:
    """The opening problem whose plan, mirrored (θ → −θ, the same current along the path), is
    this closing problem's plan — or None where the model is not mirror-symmetric.

    The check is on the model as the planner sees it: the closing grid must be the opening grid
    negated, with the torque factor odd and the cogging potential even on it (cogging and
    electrical shapes, contacts and the 5/95 % lift angles), the same start-current cap, current
    sign and limits; a gas force (opening only) breaks the symmetry."""
    if prob.direction != 'close':
        return None
    op = prob.replace(direction='open')
    if op.gas_force_peak > 0 or op.sign != prob.sign or op.voltage_bounds != prob.voltage_bounds:
        return None
    go, gc = PhaseGrid(op), PhaseGrid(prob)
    if go.theta.shape != gc.theta.shape or (go.i5, go.i95, go.i_far) != (gc.i95, gc.i5, gc.i_far):
        return None

    def same(a, b):
        return bool(np.all(np.abs(a - b) <= MIRROR_TOL * max(1.0, float(np.max(np.abs(b))))))
    ok = (same(gc.theta, -go.theta) and same(gc.kf, -go.kf) and same(gc.U - gc.U[0], go.U - go.U[0])
          and abs(gc.start_current_max - go.start_current_max) <= MIRROR_TOL * go.start_current_max
          and (gc.t595_lim, gc.total_lim, gc.landing_max, gc.imax) == (go.t595_lim, go.total_lim, go.landing_max,
                                                                       go.imax))
    return op if ok else None
