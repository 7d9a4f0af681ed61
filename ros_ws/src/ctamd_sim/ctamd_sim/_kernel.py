"""The compiled (numba) kernels of the sim: loops around ctamd_model's equations.

numpy is the reference backend.  With 16 valves the numpy path is bound by
per-call overhead (≈100 ufunc calls per RK4 sub-step), far from a 10×
real-time target at 20 kHz.  These kernels run the same sub-step — the lines
of :func:`ctamd_model.equations.rk4_substep`, compiled — as one loop over
sub-steps and valves, and flag the same events.  Valves with an event in a
sub-step are left at that sub-step's start and handed back to the plant's
event integrator, exactly as the numpy path does.  Results agree with numpy to
rounding (libm vs numpy sin/cos; bit for bit where numpy uses libm).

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

STATUS_DONE, STATUS_EVENTS, STATUS_CHECK_TRIP = 0, 1, 2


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
    def run_substeps(j0, nsub, t0, h, th, om, I, V, cb, cc, sig, cond, gas_t0, free, latched, stuck,
                     tripped, limit, P, seat, stop, ev, e_ohmic, e_bus, e_clamp):
        """Integrate sub-steps j0.. of one control step in place.

        V, cb, cc: (nsub, n) arrays (rows may repeat for a zero-order hold).
        Returns (j, status): STATUS_DONE when every sub-step is done; otherwise
        sub-step j is done for every valve except those with ev[i] = True (left
        at the sub-step's start for the event integrator), and the caller must
        resolve them (STATUS_EVENTS) and/or run the over-current check
        (STATUS_CHECK_TRIP) before calling again from j + 1.
        """
        if fingerprint == 0:
            return j0, STATUS_DONE
        n = th.shape[0]
        R = P[eq.P_R]
        for j in range(j0, nsub):
            t = t0 + j * h
            any_ev = False
            trip = False
            for i in range(n):
                ev[i] = False
                Vi = V[j, i]
                sg = sig[i]
                cd = cond[i]
                g0 = gas_t0[i]
                th0, om0, I0 = th[i], om[i], I[i]
                a1, d1 = eq.rhs(th0, om0, I0, Vi, t, g0, sg, cd, None, P, None)
                thn, omn, In, q, w = eq.rk4_substep(th0, om0, I0, Vi, t, h, free[i], sg, cd, g0, P, None, a1, d1)
                e = thn < seat or thn > stop
                if sg != 0.0 and sg * In < 0.0:
                    e = True
                    In = 0.0
                lat = latched[i]
                if lat != 0 and not stuck[i]:    # released from the contact within the sub-step?
                    if a1 * lat < 0.0:
                        e = True
                    else:
                        ae, _ = eq.rhs(thn, omn, In, Vi, t + h, g0, sg, cd, None, P, None)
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
        return tm, wm, cm, lm, st, sp

    return rk4_scalar, acceleration_scalar, run_substeps, drive_zoh, measure


if available():
    rk4_scalar, acceleration_scalar, run_substeps, drive_zoh, measure = _build(FINGERPRINT)

__all__ = ['available', 'STATUS_DONE', 'STATUS_EVENTS', 'STATUS_CHECK_TRIP']
