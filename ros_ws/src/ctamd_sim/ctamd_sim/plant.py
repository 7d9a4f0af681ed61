"""The CTAMD plant of every valve: vectorised fixed-step RK4 with event-based contacts.

States per valve (numpy arrays of shape (n,)): θm (rad), ωm (rad/s), I (A):

    J_eq·θ̈m = Kc·f_c(θe) + Kt·f_e(θe)·I + T_d          (T_d: friction, gas force)
    L·dI/dt  = V − R·I − Kt·f_e(θe)·θ̇m

(ctamd_model.equations: the one right-hand side and RK4 sub-step, whose numpy
face this class calls with arrays and whose compiled face the numba backend
and the event integrator below run).

**Integrator.**  One control step dt (default 50 µs) is split into a fixed
number of classic RK4 sub-steps (default 4, h = 12.5 µs), with the voltage held
over the control step (zero-order hold).  The fastest dynamics are smooth and
far slower than h: the electrical time constant L/R ≈ 1.9 ms, the small-swing
mechanical period ≈ 6.6 ms, the fastest electrical-angle rate ≈ 1000 rad/s
(h·ω_e ≈ 0.01).  So an explicit 4th-order scheme is accurate to ~1e-10 rad per
stroke and, with no stiff contact spring, stable with a large margin; a
variable-step solver (solve_ivp) per control step would cost ~1000× more.
Everything is vectorised across valves: one numpy call serves all of them.
The numba backend (ctamd_sim.stepper, ctamd_sim._kernel) runs the same sub-step
and the same event integrator compiled, on this class's public state.

**Contacts** (seat θm,seat and open stop θm,stop, ±92° el by default) are events,
not springs: a sub-step whose end lies beyond a contact is re-integrated from
its start with a partial RK4 step τ found by regula falsi on θ(τ) = θ_c, so
the impact happens at the contact exactly.  The velocity there (the velocity
just before contact) is recorded as the impact velocity; the valve rebounds
with −e·ω and latches (ω = 0, θ = θ_c) once the rebound is slower than
``latch_velocity``.  A latched valve stays put — the contact carries whatever
torque pushes it in (cogging, gas force) — and is released at the start of a
sub-step when the net torque pulls it off the contact.  The current keeps
evolving while latched (with no back-EMF).

**One-sign drives** pass ``sig`` (per valve 0 or ±1): where I = 0 and the
current would move to the wrong sign, dI/dt = 0 (the diodes block and the
coil floats).  A current that reaches zero inside a sub-step is an event too:
located in time, set to exactly 0, then blocked.  After every sub-step any
s·I < 0 left is projected to 0, so the current never takes the wrong sign.

The energies are integrated with the same RK4 weights: q = ∫I dt and
w = ∫I² dt per sub-step give the ohmic loss R·w and the supply/clamp energies
c·q (c: power per ampere from the drive, constant over a sub-step).
"""
from __future__ import annotations

import math

import numpy as np

from ctamd_model import ActuatorParams, TorqueMaps
from ctamd_model import equations as eq

from . import _kernel

SEAT, FREE, STOP = -1, 0, 1
MAX_EVENTS_PER_SUBSTEP = 16


class Plant:
    """Public state (arrays per valve, integrated in place by the steppers): ``th``, ``om``,
    ``I``, ``latched`` (SEAT/FREE/STOP), ``stuck``, ``free`` (1.0 where the acceleration acts),
    ``gas_t0``; energies ``e_ohmic``, ``e_bus``, ``e_clamp``; the packed parameters ``P``."""

    def __init__(self, p: ActuatorParams, n: int, *, restitution=0.0, latch_velocity=2e-3,
                 viscous=0.0, coulomb=0.0, coulomb_smoothing=0.5, gas_force_peak=0.0, gas_decay=3e-4):
        self.p = p
        self.n = n
        self.P = eq.pack(p, viscous=viscous, coulomb=coulomb, coulomb_smoothing=coulomb_smoothing,
                         gas_force_peak=gas_force_peak, gas_decay=gas_decay)
        maps = TorqueMaps(p, self.P)
        self._Pv = maps.Pv                    # the same pack as floats: cheaper to index in numpy code
        self.fast = maps.fast                 # sinusoid shapes: the compiled equations apply
        self.maps = maps.shapes               # else the shapes' numpy maps (None on the fast path)
        self.R = p.R
        self.inv_tau = self.P[eq.P_INV_TAU]
        self.gasA = self.P[eq.P_GAS]
        self.th_seat, self.th_stop = p.theta_m_seat, p.theta_m_stop
        self.e = float(restitution)
        self.latch_omega = float(latch_velocity) / p.r
        self.compiled = self.fast and _kernel.available()
        if self.compiled:
            self._rk4_1, self._accel_1 = _kernel.rk4_scalar, _kernel.acceleration_scalar
        else:
            self._rk4_1, self._accel_1 = self._rk4_py, self._accel_py
        self.th = np.zeros(n)
        self.om = np.zeros(n)
        self.I = np.zeros(n)
        self.latched = np.zeros(n, dtype=np.int8)
        self.stuck = np.zeros(n, dtype=bool)
        self.free = np.ones(n)
        self.any_latched = False
        self.e_ohmic = np.zeros(n)
        self.e_bus = np.zeros(n)
        self.e_clamp = np.zeros(n)
        self.impacts = []      # raw events (t, valve index, side, ω at contact) since last drain
        self.releases = []     # (t, valve index, side) since last drain
        self.reset_run()

    def reset_run(self):
        """No energy integrated, no gas force, no events logged (the state is set_state's)."""
        n = self.n
        # blow-down start time per valve: -inf none, +inf not yet (the closed valve is
        # pressed on its seat by the full force), finite: leaving the seat started it
        self.gas_t0 = np.full(n, -np.inf)
        self.gas_armed = np.zeros(n, dtype=bool)
        self.gas_any = False
        for arr in (self.e_ohmic, self.e_bus, self.e_clamp):
            arr[:] = 0.0
        self._cache = None
        self.impacts.clear()
        self.releases.clear()

    # -- state -------------------------------------------------------------
    def set_state(self, theta_m, omega_m=0.0, current=0.0, latched=None):
        """Place every valve; by default a valve at/beyond a contact with ω = 0 latches there."""
        th = np.broadcast_to(np.asarray(theta_m, dtype=float), (self.n,)).copy()
        om = np.broadcast_to(np.asarray(omega_m, dtype=float), (self.n,)).copy()
        cur = np.broadcast_to(np.asarray(current, dtype=float), (self.n,)).copy()
        th = np.clip(th, self.th_seat, self.th_stop)
        if latched is None:
            lat = np.where((th <= self.th_seat) & (om <= 0), SEAT,
                           np.where((th >= self.th_stop) & (om >= 0), STOP, FREE)).astype(np.int8)
        else:
            lat = np.broadcast_to(np.asarray(latched, dtype=np.int8), (self.n,)).copy()
        th = np.where(lat == SEAT, self.th_seat, np.where(lat == STOP, self.th_stop, th))
        om = np.where(lat != FREE, 0.0, om)
        self.th, self.om, self.I = th, om, cur
        self.latched = lat
        self._update_free()

    def _update_free(self):
        self._cache = None
        self.free = ((self.latched == FREE) & ~self.stuck).astype(float)
        self.any_latched = bool((self.latched != FREE).any())

    def set_stuck(self, mask):
        """Stuck valves do not move (ω = 0); when freed they latch if at a contact."""
        mask = np.asarray(mask, dtype=bool)
        newly = mask & ~self.stuck
        freed = ~mask & self.stuck
        self.stuck = mask.copy()
        if newly.any():
            self.om = np.where(newly, 0.0, self.om)
        if freed.any():
            self.latched = np.where(freed & (self.th <= self.th_seat), SEAT,
                                    np.where(freed & (self.th >= self.th_stop), STOP, self.latched)).astype(np.int8)
        self._update_free()

    def open_coils(self, mask):
        """An open coil carries no current."""
        if np.any(mask):
            self.I = np.where(mask, 0.0, self.I)

    # -- exhaust gas force ------------------------------------------------------
    def arm_gas(self, armed, loads_seat):
        """``armed``: valves whose blow-down may start now (leaving the seat starts it).  With
        ``loads_seat`` a closed armed valve carries the full force on its seat (gas_t0 = +inf)
        until it leaves; outside the window it carries none."""
        self.gas_armed = armed
        if not loads_seat:
            return
        held = armed & (self.latched == SEAT)
        g = self.gas_t0
        if held.any() or np.any(g == np.inf):
            self.gas_t0 = np.where(held, np.inf, np.where(g == np.inf, -np.inf, g))
            self.gas_any = bool(np.any(self.gas_t0 > -np.inf))

    def gas_started_since(self, t0):
        """Mask of valves whose blow-down started at or after t0."""
        return (self.gas_t0 >= t0) & np.isfinite(self.gas_t0)

    def expire_gas(self, t):
        """Forget the gas forces once every one has decayed by e^-40 (saves the exp per stage)."""
        if self.gas_any and np.all((t - self.gas_t0) * self.inv_tau > 40.0):
            self.gas_t0 = np.full(self.n, -np.inf)
            self.gas_any = False

    # -- dynamics ------------------------------------------------------------
    def _f(self, th, om, I, V, t, sig, cond, gas_t0):
        """Raw angular acceleration (not masked by contacts) and dI/dt."""
        return eq.rhs(th, om, I, V, t, gas_t0, sig, cond, None, self._Pv, self.maps)

    def substep(self, t, h, V, cbus, cclamp=None, sig=None, cond=None):
        """Advance every valve by h from time t with the drive's V (and power coefficients).

        sig: one-sign constraint per valve or None; cond: 0/1 conduction mask
        (0 = open coil) or None.  Valves with an event inside the sub-step
        (contact, release from a contact, a one-sign current reaching zero) are
        re-integrated by the scalar event integrator, which locates each event in
        time, so no event is quantised to the sub-step.
        """
        gas_t0 = self.gas_t0 if self.gas_any else None
        th, om, I = self.th, self.om, self.I
        c = self._cache
        if c is not None and c[1] is V and abs(c[0] - t) < 1e-6 * h:
            a1, d1 = c[2], c[3]
        else:
            a1, d1 = self._f(th, om, I, V, t, sig, cond, gas_t0)
        self._cache = None
        thn, omn, In, q, w = eq.rk4_substep(th, om, I, V, t, h, self.free, sig, cond, gas_t0, self._Pv, self.maps,
                                            a1, d1)
        ev = (thn < self.th_seat) | (thn > self.th_stop)
        if sig is not None:
            ev |= sig * In < 0.0
            In = np.where(sig * In < 0.0, 0.0, In)
        if self.any_latched:
            lat = self.latched
            pinned = (lat != FREE) & ~self.stuck
            ev |= pinned & (a1 * lat < 0.0)
            a_e, d_e = self._f(thn, omn, In, V, t + h, sig, cond, gas_t0)
            ev |= pinned & (a_e * lat < 0.0)
            self._cache = (t + h, V, a_e, d_e)
        if ev.any():
            self._cache = None
            for i in np.flatnonzero(ev).tolist():
                thn[i], omn[i], In[i], q[i], w[i] = self._event_step(i, t, h, V, sig, cond)
        self.th, self.om, self.I = thn, omn, In
        self.e_ohmic += self.R * w
        self.e_bus += cbus * q
        if cclamp is not None:
            self.e_clamp += cclamp * q

    # -- the scalar event integrator (rare: a few events per valve per stroke) ----------
    def _shape_maps_1(self, th):
        k, tc = self.maps(th)
        return float(k), float(tc)

    def _rk4_py(self, th, om, I, V, t, h, fr, sg, cd, g0, P):
        """Plain-Python face of the sub-step for one valve (table shapes, or no numba)."""
        r = eq.rk4_step(th, om, I, V, t, h, fr, sg, cd, g0, P, self._shape_maps_1 if self.maps else None)
        return tuple(float(x) for x in r)

    def _accel_py(self, th, om, I, V, t, sg, cd, g0, P):
        return float(eq.rhs(th, om, I, V, t, g0, sg, cd, None, P, self._shape_maps_1 if self.maps else None)[0])

    @staticmethod
    def _bracket(g, ga, b, gb):
        """Illinois regula falsi for g(τ) = 0 on [0, b] with g(0) = ga ≥ 0 > gb = g(b).

        Returns (τ, the step result at τ) with the root approached from the
        inside (g ≥ 0) so the event state is consistent with τ."""
        a = 0.0
        res_a = None
        side = 0
        tol = 1e-13 * max(b, 1e-12)
        for _ in range(60):
            if ga <= 0.0:
                return a, res_a
            m = b - gb * (b - a) / (gb - ga) if gb != ga else 0.5 * (a + b)
            if not a < m < b:
                m = 0.5 * (a + b)
            gm, res = g(m)
            if gm >= 0.0:
                a, ga, res_a = m, gm, res
                if side == 1:
                    gb *= 0.5
                side = 1
            else:
                b, gb = m, gm
                if side == -1:
                    ga *= 0.5
                side = -1
            if b - a < tol or abs(gm) < 1e-15:
                break
        if res_a is None:
            res_a = g(a)[1]
        return a, res_a

    def _event_step(self, i, t, h, V, sig, cond):
        """Valve i over [t, t+h] from its current state, stopping at each event in time order;
        returns (θ, ω, I, ∫I dt, ∫I² dt)."""
        rk4, accel, P = self._rk4_1, self._accel_1, self.P
        Vi = float(V[i]) if np.ndim(V) else float(V)
        sg = 0.0 if sig is None else float(sig[i])
        cd = 1.0 if cond is None else float(cond[i])
        g0 = float(self.gas_t0[i]) if self.gas_any else -math.inf
        th, om, I = float(self.th[i]), float(self.om[i]), float(self.I[i])
        mode = int(self.latched[i])
        stuck = bool(self.stuck[i])
        seat, stop = self.th_seat, self.th_stop
        tc, rem = t, h
        qt = wt = 0.0
        for _ in range(MAX_EVENTS_PER_SUBSTEP):
            fr = 1.0 if (mode == FREE and not stuck) else 0.0
            step = rk4(th, om, I, Vi, tc, rem, fr, sg, cd, g0, P)
            th1, om1, I1 = step[0], step[1], step[2]
            cands = []
            if fr and (th1 < seat or th1 > stop):
                c_th = seat if th1 < seat else stop
                sgn = 1.0 if th1 < seat else -1.0

                def g_contact(tau, c_th=c_th, sgn=sgn):
                    r = rk4(th, om, I, Vi, tc, tau, fr, sg, cd, g0, P)
                    return sgn * (r[0] - c_th), r
                cands.append(('contact', g_contact, sgn * (th - c_th), sgn * (th1 - c_th)))
            if sg and sg * I > 0.0 and sg * I1 < 0.0:
                def g_izero(tau):
                    r = rk4(th, om, I, Vi, tc, tau, fr, sg, cd, g0, P)
                    return sg * r[2], r
                cands.append(('izero', g_izero, sg * I, sg * I1))
            if mode != FREE and not stuck:
                def g_release(tau):
                    r = rk4(th, om, I, Vi, tc, tau, 0.0, sg, cd, g0, P)
                    Ir = r[2] if not sg or sg * r[2] >= 0.0 else 0.0
                    return mode * accel(th, om, Ir, Vi, tc + tau, sg, cd, g0, P), r
                g_start = mode * accel(th, om, I, Vi, tc, sg, cd, g0, P)
                I1p = I1 if not sg or sg * I1 >= 0.0 else 0.0
                g_end = mode * accel(th, om, I1p, Vi, tc + rem, sg, cd, g0, P)
                if g_start < 0.0 or g_end < 0.0:
                    cands.append(('release', g_release, g_start, g_end))
            if not cands:
                if sg and sg * I1 < 0.0:
                    I1 = 0.0
                th, om, I = th1, om1, I1
                qt += step[3]
                wt += step[4]
                break
            best = None
            for kind, g, ga, gb in cands:
                tau, r = (0.0, None) if ga <= 0.0 else self._bracket(g, ga, rem, gb)
                if best is None or tau < best[1]:
                    best = (kind, tau, r)
            kind, tau, r = best
            if r is not None:
                th, om, I = r[0], r[1], r[2]
                qt += r[3]
                wt += r[4]
            tc += tau
            rem -= tau
            if kind == 'contact':
                side = SEAT if th1 < seat else STOP
                th = seat if side == SEAT else stop
                self.impacts.append((tc, i, side, om))
                reb = -self.e * om
                if abs(reb) < self.latch_omega or reb * side > 0.0:
                    mode, om = side, 0.0
                else:
                    om = reb
            elif kind == 'izero':
                I = 0.0
            else:   # release
                self.releases.append((tc, i, mode))
                if self.gasA and mode == SEAT and self.gas_armed[i]:
                    g0 = tc
                    self.gas_t0[i] = tc
                    self.gas_armed[i] = False
                    self.gas_any = True
                mode = FREE
            if rem <= 0.0:
                break
        if sg and sg * I < 0.0:
            I = 0.0
        if mode != int(self.latched[i]):
            self.latched[i] = mode
            self.free[i] = 1.0 if (mode == FREE and not stuck) else 0.0
            self.any_latched = bool((self.latched != FREE).any())
        return th, om, I, qt, wt

    # -- diagnostics -----------------------------------------------------------
    def mechanical_energy(self):
        """Kinetic + cogging potential per valve, J (ctamd_model's definition)."""
        from ctamd_model import mechanical_energy
        return mechanical_energy(self.p, self.th, self.om)

    def magnetic_energy(self):
        from ctamd_model import magnetic_energy
        return magnetic_energy(self.p, self.I)
