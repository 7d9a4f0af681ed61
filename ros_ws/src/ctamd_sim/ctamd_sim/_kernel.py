"""Optional compiled (numba) twin of Plant's vectorised sub-step, for speed.

numpy is the reference backend.  With 16 valves the numpy path is bound by
per-call overhead (≈100 ufunc calls per RK4 sub-step, ~0.5–1 µs each, ~300 µs
per control step), far from a 10× real-time target at 20 kHz.  This kernel
runs the same algorithm — the same RK4 stages, the same event flags — as one
compiled loop over sub-steps and valves.  Valves with an event in a sub-step
are left at that sub-step's start and handed back to Plant's scalar event
integrator (Python), exactly as the numpy path does, so both backends share
the event logic; values agree to rounding (libm vs numpy sin/cos).

Only the default sinusoidal torque shapes are compiled; a table shape falls
back to numpy.  ``available()`` is False when numba is not installed.
"""
from __future__ import annotations

import math

import numpy as np

try:
    import numba
    from numba import njit
except ImportError:   # optional dependency
    numba = None

STATUS_DONE, STATUS_EVENTS, STATUS_CHECK_TRIP = 0, 1, 2


def available() -> bool:
    return numba is not None


if numba is not None:

    @njit(cache=True, inline='always')
    def _f(th, om, I, V, t, sg, cd, g0, P):
        pp, kt, kc2, R, invL, invJ, visc, coul, inv_ws, gasA, inv_tau = (
            P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10])
        x = pp * th
        s = math.sin(x)
        k = kt * s
        tq = kc2 * s * math.cos(x) + k * I
        if visc != 0.0:
            tq = tq - visc * om
        if coul != 0.0:
            tq = tq - coul * math.tanh(om * inv_ws)
        if g0 != -math.inf:
            tq = tq - gasA * math.exp(min(g0 - t, 0.0) * inv_tau)
        di = (V - R * I - k * om) * invL
        if sg != 0.0 and I == 0.0 and sg * di < 0.0:
            di = 0.0
        if cd == 0.0:
            di = 0.0
        return tq * invJ, di

    @njit(cache=True, inline='always')
    def _di(I, V, k, sg, cd, P):
        """dI/dt at ω = 0 (as _f: V − R·I − k·0)."""
        di = (V - P[3] * I - k * 0.0) * P[4]
        if sg != 0.0 and I == 0.0 and sg * di < 0.0:
            di = 0.0
        if cd == 0.0:
            di = 0.0
        return di

    @njit(cache=True, inline='always')
    def _static_torque(T0, k, I, t, g0, P):
        """Torque at ω = 0 (as _f: friction terms vanish exactly)."""
        tq = T0 + k * I
        if P[6] != 0.0:
            tq = tq - P[6] * 0.0
        if P[7] != 0.0:
            tq = tq - P[7] * math.tanh(0.0 * P[8])
        if g0 != -math.inf:
            tq = tq - P[9] * math.exp(min(g0 - t, 0.0) * P[10])
        return tq

    @njit(cache=True)
    def run_substeps(j0, nsub, t0, h, th, om, I, V, cb, cc, sig, cond, gas_t0, free, latched, stuck,
                     tripped, limit, P, seat, stop, ev, e_ohmic, e_bus, e_clamp):
        """Integrate sub-steps j0.. of one control step in place.

        V, cb, cc: (nsub, n) arrays (rows may repeat for a zero-order hold).
        Returns (j, status): STATUS_DONE when every sub-step is done; otherwise
        sub-step j is done for every valve except those with ev[i] = True (left
        at the sub-step's start for the scalar event integrator), and the
        caller must resolve them (STATUS_EVENTS) and/or run the over-current
        check (STATUS_CHECK_TRIP) before calling again from j + 1.
        """
        n = th.shape[0]
        R = P[3]
        for j in range(j0, nsub):
            t = t0 + j * h
            hh = 0.5 * h
            h6 = h / 6.0
            any_ev = False
            trip = False
            for i in range(n):
                ev[i] = False
                Vi = V[j, i]
                sg = sig[i]
                cd = cond[i]
                g0 = gas_t0[i]
                fr = free[i]
                th0, om0, I0 = th[i], om[i], I[i]
                if fr == 0.0 and om0 == 0.0:
                    # latched or stuck: θ and ω stay, so the trig is constant over the stages and
                    # only the (linear) current moves — the same arithmetic as the general path
                    x = P[0] * th0
                    sn = math.sin(x)
                    k = P[1] * sn
                    T0 = P[2] * sn * math.cos(x)
                    d1 = _di(I0, Vi, k, sg, cd, P)
                    I2 = I0 + hh * d1
                    d2 = _di(I2, Vi, k, sg, cd, P)
                    I3 = I0 + hh * d2
                    d3 = _di(I3, Vi, k, sg, cd, P)
                    I4 = I0 + h * d3
                    d4 = _di(I4, Vi, k, sg, cd, P)
                    In = I0 + h6 * (d1 + 2.0 * (d2 + d3) + d4)
                    q = h6 * (I0 + 2.0 * (I2 + I3) + I4)
                    w = h6 * (I0 * I0 + 2.0 * (I2 * I2 + I3 * I3) + I4 * I4)
                    e = False
                    if sg != 0.0 and sg * In < 0.0:
                        e = True
                        In = 0.0
                    lat = latched[i]
                    if lat != 0 and not stuck[i]:
                        a1r = _static_torque(T0, k, I0, t, g0, P) * P[5]
                        ae = _static_torque(T0, k, In, t + h, g0, P) * P[5]
                        if a1r * lat < 0.0 or ae * lat < 0.0:
                            e = True
                    if e:
                        ev[i] = True
                        any_ev = True
                        continue
                    I[i] = In
                    e_ohmic[i] += R * w
                    e_bus[i] += cb[j, i] * q
                    e_clamp[i] += cc[j, i] * q
                    if abs(In) > limit and not tripped[i] and cd != 0.0:
                        trip = True
                    continue
                a1, d1 = _f(th0, om0, I0, Vi, t, sg, cd, g0, P)
                a1r = a1
                a1 = a1 * fr
                om2 = om0 + hh * a1
                I2 = I0 + hh * d1
                a2, d2 = _f(th0 + hh * om0, om2, I2, Vi, t + hh, sg, cd, g0, P)
                a2 = a2 * fr
                om3 = om0 + hh * a2
                I3 = I0 + hh * d2
                a3, d3 = _f(th0 + hh * om2, om3, I3, Vi, t + hh, sg, cd, g0, P)
                a3 = a3 * fr
                om4 = om0 + h * a3
                I4 = I0 + h * d3
                a4, d4 = _f(th0 + h * om3, om4, I4, Vi, t + h, sg, cd, g0, P)
                a4 = a4 * fr
                thn = th0 + h6 * (om0 + 2.0 * (om2 + om3) + om4)
                omn = om0 + h6 * (a1 + 2.0 * (a2 + a3) + a4)
                In = I0 + h6 * (d1 + 2.0 * (d2 + d3) + d4)
                q = h6 * (I0 + 2.0 * (I2 + I3) + I4)
                w = h6 * (I0 * I0 + 2.0 * (I2 * I2 + I3 * I3) + I4 * I4)
                e = thn < seat or thn > stop
                if sg != 0.0 and sg * In < 0.0:
                    e = True
                    In = 0.0
                lat = latched[i]
                if lat != 0 and not stuck[i]:
                    if a1r * lat < 0.0:
                        e = True
                    else:
                        ae, _ = _f(thn, omn, In, Vi, t + h, sg, cd, g0, P)
                        if ae * lat < 0.0:
                            e = True
                if e:
                    ev[i] = True
                    any_ev = True
                    continue
                th[i], om[i], I[i] = thn, omn, In
                e_ohmic[i] += R * w
                e_bus[i] += cb[j, i] * q
                e_clamp[i] += cc[j, i] * q
                if abs(In) > limit and not tripped[i] and cd != 0.0:
                    trip = True
            if any_ev:
                return j, STATUS_EVENTS
            if trip:
                return j, STATUS_CHECK_TRIP
        return nsub, STATUS_DONE

    @njit(cache=True)
    def drive_zoh(v_cmd, s, tripped, oc, sign, lo, hi, single, unipolar, vbus, vclamp, tol, V2, cb2, cc2, sig):
        """Compiled twin of Drive.sanitize + Drive.outputs (averaged voltage, zero-order hold).

        Fills V2, cb2, cc2 (rows = sub-steps) and sig; returns the number of
        entries that were NaN, ±inf or over range."""
        n = v_cmd.shape[0]
        nsub = V2.shape[0]
        span = hi - lo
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
            d = (u - lo) / span
            si = s[i]
            if tripped[i]:
                d = 0.0
                Vi = si * lo
            else:
                Vi = si * u
            if single:
                cbi = d * (vbus * si)
                cci = (1.0 - d) * (vclamp * si)
            else:
                cbi = Vi
                cci = 0.0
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
    def measure(th, om, I, latched, q, r, seat, stop, band, measure_velocity, armed_seat, armed_stop):
        """Compiled twin of the ideal/quantised part of EngineSim._measure plus the landing
        arming flags; returns fresh (theta, omega, current, lift, seated, at_stop)."""
        n = th.shape[0]
        tm = np.empty(n)
        wm = np.empty(n)
        cm = np.empty(n)
        lm = np.empty(n)
        st = np.empty(n, dtype=np.bool_)
        sp = np.empty(n, dtype=np.bool_)
        inv = 1.0 / (stop - seat)
        for i in range(n):
            x = th[i]
            tq = np.rint(x / q) * q if q != 0.0 else x
            tm[i] = tq
            lm[i] = r * (tq - seat)
            wm[i] = om[i] if measure_velocity else np.nan
            cm[i] = I[i]
            st[i] = latched[i] == -1
            sp[i] = latched[i] == 1
            frac = (x - seat) * inv
            if frac > band:
                armed_seat[i] = True
            if frac < 1.0 - band:
                armed_stop[i] = True
        return tm, wm, cm, lm, st, sp
