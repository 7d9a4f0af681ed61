"""The compiled (numba) kernels of the sim: loops around ctamd_model's equations.

numpy is the reference backend.  With 16 valves the numpy path is bound by
per-call overhead (≈100 ufunc calls per RK4 sub-step), far from a 10×
real-time target at 20 kHz.  These kernels run the same sub-step — the lines
of :func:`ctamd_model.equations.rk4_substep`, compiled — as one loop over
sub-steps and valves, and flag the same events.  A valve with an event in a
sub-step goes through :func:`event_step` there, the compiled twin of the
plant's scalar event integrator (Plant._event_step: the same candidates, the
same Illinois regula falsi, the same order), so contacts, releases and current
zeros never leave compiled code.  Results agree with numpy to rounding (libm
vs numpy sin/cos; bit for bit where numpy uses libm).

**Latched valves.**  A valve latched at a contact (θ and ω pinned, ω = 0) with
0 V applied and no gas force obeys dI/dt = −(R/L)·I, a linear equation, so
RK4's sub-step is a fixed polynomial of x = h·R/L times the current:
I⁺ = c_I·I, ∫I dt = c_q·I, ∫I² dt = c_w·I² (:func:`latched_coefficients`,
the RK4 stages multiplied out).  Such a valve costs three multiplies per
sub-step instead of four right-hand sides plus the release check; the net
torque at the contact is affine in I and I only shrinks towards 0, so when it
holds the valve at the step's start current and at zero current it holds it
over the whole step (checked once per control step).  The state stays what
RK4 gives, to rounding.

Only the sinusoid torque shapes compile (ctamd_model.TorqueMaps); a table shape
runs on numpy.  ``available()`` is False when numba is not installed.

The kernels are built in :func:`_build` around ctamd_model's source
fingerprint, so numba's disk cache is invalidated when the physics changes.
"""
from __future__ import annotations

import math

import numpy as np

from ctamd_model import equations as eq
from ctamd_model.energy import bus_coefficient, clamp_coefficient, duty
from ctamd_model.jit import FINGERPRINT, available, njit
from ctamd_model.kinematics import lift_of

STATUS_DONE, STATUS_CHECK_TRIP = 0, 2
SIM_DONE, SIM_TRIP, SIM_LOG_FULL, SIM_NOISE = 0, 1, 2, 3


def latched_coefficients(P, h):
    """(c_I, c_q, c_w): one RK4 sub-step of length h of dI/dt = −(R/L)·I (a latched valve at 0 V,
    ω = 0), multiplied out: I⁺ = c_I·I, ∫I dt = c_q·I, ∫I² dt = c_w·I² (rk4_substep's stages
    I₂ = a·I, I₃ = b·I, I₄ = c·I)."""
    x = h * P[eq.P_R] * P[eq.P_INV_L]
    a = 1.0 - 0.5 * x
    b = 1.0 - 0.5 * x * a
    c = 1.0 - x * b
    s = 1.0 + 2.0 * (a + b) + c
    return np.array([1.0 - x / 6.0 * s, h / 6.0 * s, h / 6.0 * (1.0 + 2.0 * (a * a + b * b) + c * c)])


def _build(fingerprint):
    @njit(cache=True)
    def rk4_scalar(th, om, I, V, t, h, fr, sg, cd, g0, P):
        """One valve's sub-step (for the plant's event integrator): (θ, ω, I, ∫I dt, ∫I² dt)."""
        if fingerprint == 0:        # never: ties the cache to ctamd_model's source
            return th, om, I, 0.0, 0.0
        return eq.rk4_step(th, om, I, V, t, h, fr, sg, cd, g0, P, None)

    @njit(cache=True)
    def acceleration_scalar(th, om, I, V, t, sg, cd, g0, P):
        """One valve's θ̈m (unmasked)."""
        if fingerprint == 0:
            return 0.0
        return eq.rhs(th, om, I, V, t, g0, sg, cd, None, P, None)[0]

    @njit(cache=True)
    def bracket(kind, ga, b, gb, th, om, I, Vi, tc, fr, sg, cd, g0, P, c_th, sgn, mode):
        """Plant._bracket for one event kind (0 contact, 1 current zero, 2 release): the
        Illinois regula falsi on [0, b], root approached from inside; (τ, θ, ω, I, q, w)."""
        a = 0.0
        have = False
        ra0 = ra1 = ra2 = ra3 = ra4 = 0.0
        side = 0
        tol = 1e-13 * max(b, 1e-12)
        for _ in range(60):
            if ga <= 0.0:
                return a, ra0, ra1, ra2, ra3, ra4
            m = b - gb * (b - a) / (gb - ga) if gb != ga else 0.5 * (a + b)
            if not a < m < b:
                m = 0.5 * (a + b)
            gm, r0, r1, r2, r3, r4 = event_g(kind, m, th, om, I, Vi, tc, fr, sg, cd, g0, P, c_th, sgn, mode)
            if gm >= 0.0:
                a, ga = m, gm
                ra0, ra1, ra2, ra3, ra4 = r0, r1, r2, r3, r4
                have = True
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
        if not have:
            _, ra0, ra1, ra2, ra3, ra4 = event_g(kind, a, th, om, I, Vi, tc, fr, sg, cd, g0, P, c_th, sgn, mode)
        return a, ra0, ra1, ra2, ra3, ra4

    @njit(cache=True)
    def event_g(kind, tau, th, om, I, Vi, tc, fr, sg, cd, g0, P, c_th, sgn, mode):
        """The event function of Plant._event_step's candidates at τ, and the step result there."""
        if kind == 2:
            r0, r1, r2, r3, r4 = eq.rk4_step(th, om, I, Vi, tc, tau, 0.0, sg, cd, g0, P, None)
            Ir = r2 if (sg == 0.0 or sg * r2 >= 0.0) else 0.0
            g = mode * eq.rhs(th, om, Ir, Vi, tc + tau, g0, sg, cd, None, P, None)[0]
            return g, r0, r1, r2, r3, r4
        r0, r1, r2, r3, r4 = eq.rk4_step(th, om, I, Vi, tc, tau, fr, sg, cd, g0, P, None)
        if kind == 0:
            return sgn * (r0 - c_th), r0, r1, r2, r3, r4
        return sg * r2, r0, r1, r2, r3, r4

    @njit(cache=True)
    def event_step(i, t, h, Vi, sg, cd, th, om, I, latched, free, stuck, gas_t0, gas_armed, gasA, P, seat, stop,
                   restitution, latch_omega, imp, n_imp, rel, n_rel):
        """Plant._event_step, compiled: valve i over [t, t+h] from (θ, ω, I), stopping at each event
        in time order.  Updates latched/free/gas arrays in place, appends impacts (t, i, side, ω)
        to ``imp`` and releases (t, i, side) to ``rel`` (counts in n_imp[0], n_rel[0]); returns
        (θ, ω, I, ∫I dt, ∫I² dt)."""
        g0 = gas_t0[i]
        mode = int(latched[i])
        stk = stuck[i]
        tc, rem = t, h
        qt = wt = 0.0
        for _ in range(16):          # plant.MAX_EVENTS_PER_SUBSTEP
            fr = 1.0 if (mode == 0 and not stk) else 0.0
            th1, om1, I1, q1, w1 = eq.rk4_step(th, om, I, Vi, tc, rem, fr, sg, cd, g0, P, None)
            best_kind = -1
            best_tau = 0.0
            b0 = b1 = b2 = b3 = b4 = 0.0
            best_none = True
            c_th = 0.0
            sgn = 0.0
            for kind in range(3):
                ga = gb = 0.0
                if kind == 0:
                    if not (fr != 0.0 and (th1 < seat or th1 > stop)):
                        continue
                    c_th = seat if th1 < seat else stop
                    sgn = 1.0 if th1 < seat else -1.0
                    ga, gb = sgn * (th - c_th), sgn * (th1 - c_th)
                elif kind == 1:
                    if not (sg != 0.0 and sg * I > 0.0 and sg * I1 < 0.0):
                        continue
                    ga, gb = sg * I, sg * I1
                else:
                    if not (mode != 0 and not stk):
                        continue
                    ga = mode * eq.rhs(th, om, I, Vi, tc, g0, sg, cd, None, P, None)[0]
                    I1p = I1 if (sg == 0.0 or sg * I1 >= 0.0) else 0.0
                    gb = mode * eq.rhs(th, om, I1p, Vi, tc + rem, g0, sg, cd, None, P, None)[0]
                    if not (ga < 0.0 or gb < 0.0):
                        continue
                if ga <= 0.0:
                    tau, none = 0.0, True
                    r0 = r1 = r2 = r3 = r4 = 0.0
                else:
                    tau, r0, r1, r2, r3, r4 = bracket(kind, ga, rem, gb, th, om, I, Vi, tc, fr, sg, cd, g0, P,
                                                      c_th, sgn, mode)
                    none = False
                if best_kind < 0 or tau < best_tau:
                    best_kind, best_tau, best_none = kind, tau, none
                    b0, b1, b2, b3, b4 = r0, r1, r2, r3, r4
            if best_kind < 0:
                if sg != 0.0 and sg * I1 < 0.0:
                    I1 = 0.0
                th, om, I = th1, om1, I1
                qt += q1
                wt += w1
                break
            if not best_none:
                th, om, I = b0, b1, b2
                qt += b3
                wt += b4
            tc += best_tau
            rem -= best_tau
            if best_kind == 0:
                side = -1 if th1 < seat else 1
                th = seat if side == -1 else stop
                k = n_imp[0]
                if k < imp.shape[0]:
                    imp[k, 0], imp[k, 1], imp[k, 2], imp[k, 3] = tc, i, side, om
                n_imp[0] = k + 1
                reb = -restitution * om
                if abs(reb) < latch_omega or reb * side > 0.0:
                    mode, om = side, 0.0
                else:
                    om = reb
            elif best_kind == 1:
                I = 0.0
            else:
                k = n_rel[0]
                if k < rel.shape[0]:
                    rel[k, 0], rel[k, 1], rel[k, 2] = tc, i, mode
                n_rel[0] = k + 1
                if gasA != 0.0 and mode == -1 and gas_armed[i]:
                    g0 = tc
                    gas_t0[i] = tc
                    gas_armed[i] = False
                mode = 0
            if rem <= 0.0:
                break
        if sg != 0.0 and sg * I < 0.0:
            I = 0.0
        if mode != latched[i]:
            latched[i] = mode
            free[i] = 1.0 if (mode == 0 and not stk) else 0.0
        return th, om, I, qt, wt

    @njit(cache=True)
    def run_substeps(j0, nsub, t0, h, th, om, I, V, cb, cc, sig, cond, gas_t0, free, latched, stuck,
                     tripped, limit, P, seat, stop, lat_c, gas_armed, gasA, restitution, latch_omega,
                     e_ohmic, e_bus, e_clamp, imp, n_imp, rel, n_rel):
        """Integrate sub-steps j0.. of one control step in place, events included.

        V, cb, cc: (nsub, n) arrays (rows may repeat for a zero-order hold).  A valve with an event
        in a sub-step is integrated over it by :func:`event_step` from the sub-step's start.  A
        latched valve at 0 V without gas force takes the closed-form sub-step (``lat_c`` =
        latched_coefficients, module doc).  Returns (j, status): STATUS_DONE when every sub-step is
        done; STATUS_CHECK_TRIP when a current passed the limit in sub-step j (done): the caller
        runs the over-current check and calls again from j + 1.
        """
        if fingerprint == 0:
            return j0, STATUS_DONE
        n = th.shape[0]
        R = P[eq.P_R]
        c_i, c_q, c_w = lat_c[0], lat_c[1], lat_c[2]
        # latched valves the contact holds at their present current and at 0 A (module doc): the net
        # torque there is affine in I and θ stays, so this holds while the current decays at 0 V
        hold = np.empty(n, dtype=np.bool_)
        for i in range(n):
            lat = latched[i]
            hold[i] = False
            if lat != 0 and cond[i] == 1.0 and gas_t0[i] == -math.inf and om[i] == 0.0 and not stuck[i]:
                k_f, t_c = eq.torque_maps(th[i], P)
                hold[i] = (t_c + k_f * I[i]) * lat >= 0.0 and t_c * lat >= 0.0
        for j in range(j0, nsub):
            t = t0 + j * h
            trip = False
            for i in range(n):
                Vi = V[j, i]
                if hold[i]:
                    if Vi == 0.0:
                        I0 = I[i]
                        q = c_q * I0
                        I[i] = c_i * I0
                        e_ohmic[i] += R * (c_w * I0 * I0)
                        e_bus[i] += cb[j, i] * q
                        e_clamp[i] += cc[j, i] * q
                        continue
                    hold[i] = False
                sg = sig[i]
                cd = cond[i]
                g0 = gas_t0[i]
                th0, om0, I0 = th[i], om[i], I[i]
                lat = latched[i]
                a1, d1 = eq.rhs(th0, om0, I0, Vi, t, g0, sg, cd, None, P, None)
                thn, omn, In, q, w = eq.rk4_substep(th0, om0, I0, Vi, t, h, free[i], sg, cd, g0, P, None, a1, d1)
                e = thn < seat or thn > stop
                if sg != 0.0 and sg * In < 0.0:
                    e = True
                    In = 0.0
                if lat != 0 and not stuck[i]:    # released from the contact within the sub-step?
                    if a1 * lat < 0.0:
                        e = True
                    else:
                        ae, _ = eq.rhs(thn, omn, In, Vi, t + h, g0, sg, cd, None, P, None)
                        if ae * lat < 0.0:
                            e = True
                if e:
                    thn, omn, In, q, w = event_step(i, t, h, Vi, sg, cd, th0, om0, I0, latched, free, stuck, gas_t0,
                                                    gas_armed, gasA, P, seat, stop, restitution, latch_omega,
                                                    imp, n_imp, rel, n_rel)
                th[i], om[i], I[i] = thn, omn, In
                e_ohmic[i] += R * w
                e_bus[i] += cb[j, i] * q
                e_clamp[i] += cc[j, i] * q
                if abs(In) > limit and not tripped[i] and cd != 0.0:
                    trip = True
            if trip:
                return j, STATUS_CHECK_TRIP
        return nsub, STATUS_DONE

    @njit(cache=True)
    def drive_zoh(v_cmd, s, tripped, oc, sign, lo, hi, single, unipolar, vbus, vclamp, tol, V2, cb2, cc2, sig):
        """Compiled twin of Drive.sanitize + Drive.outputs (averaged voltage, zero-order hold).

        Fills V2, cb2, cc2 (rows = sub-steps) and sig; returns the number of
        entries that were NaN, ±inf or over range."""
        if fingerprint == 0:
            return 0
        n = v_cmd.shape[0]
        nsub = V2.shape[0]
        count = 0
        for i in range(n):
            u = sign * v_cmd[i]
            if not math.isfinite(u) or u > hi + tol or u < lo - tol:
                count += 1
                if math.isnan(u):
                    u = 0.0
            u = min(max(u, lo), hi)      # the clean command, in carried-direction coordinates
            if not unipolar:
                u = sign * u             # H-bridge: sign = +1, plain volts
            d = duty(u, lo, hi)
            si = s[i]
            if tripped[i]:
                d = 0.0
                Vi = si * lo
            else:
                Vi = si * u
            cbi = bus_coefficient(single, d, Vi, vbus, si)
            cci = clamp_coefficient(d, vclamp, si) if single else 0.0
            if oc[i]:
                Vi = 0.0
            if unipolar or tripped[i]:
                sig[i] = si
            else:
                sig[i] = 0.0
            for j in range(nsub):
                V2[j, i] = Vi
                cb2[j, i] = cbi
                cc2[j, i] = cci
        return count

    @njit(cache=True)
    def measure_into(th, om, I, latched, q, r, seat, stop, band, measure_velocity, armed_seat, armed_stop,
                     tm, wm, cm, lm, st, sp):
        """The ideal/quantised sensors plus the landing arming flags, into the given arrays."""
        n = th.shape[0]
        inv = 1.0 / (stop - seat)
        for i in range(n):
            x = th[i]
            tq = np.rint(x / q) * q if q != 0.0 else x
            tm[i] = tq
            lm[i] = lift_of(tq, r, seat)
            wm[i] = om[i] if measure_velocity else np.nan
            cm[i] = I[i]
            st[i] = latched[i] == -1
            sp[i] = latched[i] == 1
            frac = (x - seat) * inv
            if frac > band:
                armed_seat[i] = True
            if frac < 1.0 - band:
                armed_stop[i] = True

    @njit(cache=True)
    def measure(th, om, I, latched, q, r, seat, stop, band, measure_velocity, armed_seat, armed_stop):
        """Compiled twin of the ideal/quantised sensors plus the landing arming flags; returns
        fresh (theta, omega, current, lift, seated, at_stop)."""
        n = th.shape[0]
        tm = np.empty(n)
        wm = np.empty(n)
        cm = np.empty(n)
        lm = np.empty(n)
        st = np.empty(n, dtype=np.bool_)
        sp = np.empty(n, dtype=np.bool_)
        if fingerprint == 0:
            return tm, wm, cm, lm, st, sp
        measure_into(th, om, I, latched, q, r, seat, stop, band, measure_velocity, armed_seat, armed_stop,
                     tm, wm, cm, lm, st, sp)
        return tm, wm, cm, lm, st, sp

    @njit(cache=True)
    def sim_step(v_cmd, ds, tripped, oc, sign, lo, hi, single, unipolar, vbus, vclamp, tol, V2, cb2, cc2, sig_a,
                 cond_a, gas_t0, free, latched, stuck, limit, P, seat, stop, lat_c, gas_armed, gasA, restitution,
                 latch_omega, th, om, I, e_ohmic, e_bus, e_clamp, imp, n_imp, rel, n_rel, nsub, dt, crank, si,
                 r, armed_seat, armed_stop, last_v, land_count, ilog, n_ilog, rlog, n_rlog, q, band, measure_velocity,
                 sigma, noise, noise_row, m_th, m_om, m_cur, m_lift, m_seat, m_stop, applied, counters, backup):
        """One EngineSim step without faults, gas force or PWM (ctamd_bringup's composed loop):
        drive → sub-steps with events → crank → impacts and landings → sensors.  Returns SIM_DONE;
        SIM_TRIP (an over-current trip: the plant is put back as it was, EngineSim.step must run
        it), or SIM_LOG_FULL / SIM_NOISE before anything changed (drain the logs, refill the noise)."""
        n = th.shape[0]
        if n_ilog[0] + imp.shape[0] > ilog.shape[0] or n_rlog[0] + rel.shape[0] > rlog.shape[0]:
            return SIM_LOG_FULL
        if sigma != 0.0 and noise_row[0] >= noise.shape[0]:
            return SIM_NOISE
        if fingerprint == 0:
            return SIM_DONE
        for i in range(n):      # the plant as it was, should an over-current trip need EngineSim.step
            backup[0, i], backup[1, i], backup[2, i], backup[3, i] = th[i], om[i], I[i], latched[i]
            backup[4, i], backup[5, i], backup[6, i], backup[7, i] = free[i], e_ohmic[i], e_bus[i], e_clamp[i]
        nclamp = drive_zoh(v_cmd, ds, tripped, oc, sign, lo, hi, single, unipolar, vbus, vclamp, tol, V2, cb2, cc2,
                           sig_a)
        t0 = si[0] * dt
        n_imp[0] = 0
        n_rel[0] = 0
        j, status = run_substeps(0, nsub, t0, dt / nsub, th, om, I, V2, cb2, cc2, sig_a, cond_a, gas_t0, free,
                                 latched, stuck, tripped, limit, P, seat, stop, lat_c, gas_armed, gasA, restitution,
                                 latch_omega, e_ohmic, e_bus, e_clamp, imp, n_imp, rel, n_rel)
        if status != STATUS_DONE:
            for i in range(n):
                th[i], om[i], I[i], latched[i] = backup[0, i], backup[1, i], backup[2, i], backup[3, i]
                free[i], e_ohmic[i], e_bus[i], e_clamp[i] = backup[4, i], backup[5, i], backup[6, i], backup[7, i]
            n_imp[0] = 0
            n_rel[0] = 0
            return SIM_TRIP
        counters[0] += nclamp
        for i in range(n):
            applied[i] = V2[0, i]
        # the crank (Crank.step)
        s0 = crank[0]
        dmax = crank[3] * dt
        s1 = s0 + min(max(crank[2] - s0, -dmax), dmax)
        crank[0] = s1
        crank[1] += 3.0 * (s0 + s1) * dt
        si[0] += 1
        # impacts: a landing is the first impact after the valve left the contact's band (EngineSim)
        k = si[0] - 1
        for e in range(n_imp[0]):
            t, i, side, omc = imp[e, 0], int(imp[e, 1]), int(imp[e, 2]), imp[e, 3]
            vel = abs(r * omc)
            landing = armed_seat[i] if side == -1 else armed_stop[i]
            if landing:
                if side == -1:
                    armed_seat[i] = False
                else:
                    armed_stop[i] = False
                last_v[i] = vel
                land_count[i] += 1
            w = n_ilog[0]
            ilog[w, 0], ilog[w, 1], ilog[w, 2], ilog[w, 3], ilog[w, 4], ilog[w, 5] = (t, k, i, side, vel,
                                                                                   1.0 if landing else 0.0)
            n_ilog[0] = w + 1
        for e in range(n_rel[0]):
            w = n_rlog[0]
            rlog[w, 0], rlog[w, 1], rlog[w, 2] = rel[e, 0], rel[e, 1], rel[e, 2]
            n_rlog[0] = w + 1
        n_imp[0] = 0
        n_rel[0] = 0
        measure_into(th, om, I, latched, q, r, seat, stop, band, measure_velocity, armed_seat, armed_stop,
                     m_th, m_om, m_cur, m_lift, m_seat, m_stop)
        if sigma != 0.0:
            row = noise_row[0]
            for i in range(n):
                m_cur[i] = m_cur[i] + sigma * noise[row, i]
            noise_row[0] = row + 1
        return SIM_DONE

    return rk4_scalar, acceleration_scalar, run_substeps, drive_zoh, measure, sim_step


if available():
    rk4_scalar, acceleration_scalar, run_substeps, drive_zoh, measure, sim_step = _build(FINGERPRINT)

__all__ = ['available', 'latched_coefficients', 'STATUS_DONE', 'STATUS_CHECK_TRIP']
