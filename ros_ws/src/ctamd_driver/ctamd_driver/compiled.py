"""DriverCore's step compiled: every valve's per-step work in one numba call.

What runs here, per step and valve, in DriverCore's stage order: measure
(new impacts), observe (:func:`ctamd_driver.observer.predict` and the
correction), advance (precharge → track → landing, latch confirmation,
finishing a transition), reference (the active plan's sample), the
supervisor's per-step checks, the plan lock of each pending event and the
crank-angle scheduler (starting a transition), control
(:func:`ctamd_driver.controller.tracking_law`, precharge ramps, the
zero-current loop) and the event metrics' accumulation.  The equations are
ctamd_model's and the driver's jitable functions; this is the loop around
them, and results equal DriverCore's numpy path (the reference it is tested
against) to rounding.

What stays in Python (per event, not per step): the EventMetrics of a finished
transition and its labels, log lines, counters of events, and every step on
which something unusual happens.  A step is handed back *before* anything of
it changed (status FALLBACK) when it needs the numpy path: a sensor NaN, a
plant fault, any active fault, a supervisor trip that would happen in it
(over-current, hard or missed landing, a tracking count about to reach its
debounce), a throttled log summary due, or a non-positive engine speed.
Learning (ILC) and a disabled driver always take the numpy path.

Starts, finishes and skipped openings are appended to ``log`` (rows of
LOG_WIDTH floats, kinds LOG_BEGIN / LOG_FINISH / LOG_MISS), which DriverCore
turns into EventMetrics and log lines after the call (``drain``).
"""
from __future__ import annotations

import math

import numpy as np

from ctamd_model import equations as eq
from ctamd_model.energy import bus_coefficient, duty, ohmic_increment
from ctamd_model.jit import FINGERPRINT, available, njit
from ctamd_model.kinematics import lift_of
from ctamd_model.metrics import crossing

from .controller import tracking_law
from .observer import predict

IDLE, PRECHARGE, TRACK, LANDING = range(4)
STEP_DONE, STEP_FALLBACK, STEP_LOG_FULL = 0, 1, 2
LOG_BEGIN, LOG_FINISH, LOG_MISS = 1.0, 2.0, 3.0
LOG_WIDTH = 12

# constants, packed (DriverKernel.C)
(C_DT, C_R, C_SEAT, C_HUMP, C_CONFIRM, C_TIMEOUT, C_OC, C_HARD, C_TOL, C_DEBOUNCE, C_MAXLATE, C_BUS, C_KPI, C_L,
 C_ALPHA, C_DIST, C_LO, C_HI, C_REC_R, C_SINGLE, C_VBUS, C_VCLAMP, C_SIGN, C_STOP, C_L0, C_L1, C_L2,
 C_NOFAULT) = range(28)
C_SIZE = 28
# rows of the ``out`` (float) and ``flags`` (bool) arrays
OUT_REF_TH, OUT_REF_OM, OUT_REF_CUR, OUT_REF_VOL, OUT_REF_LIFT, OUT_REF_EXT, OUT_IREF, OUT_V, OUT_LIFT_HAT = range(9)
OUT_ROWS = 9
FL_NEW_IMP, FL_FB, FL_ZERO, FL_TRANSIT, FL_CAN = range(5)
FL_ROWS = 5


crossing_c = njit(crossing) if available() else crossing    # the metrics' crossing rule, compiled


def _build(fingerprint):

    @njit(cache=True)
    def driver_step(C, K, P, t, th_m, i_m, seated, at_stop, volt, pfault, imp_count, imp_v, crank, rpm, cycle,
                    ob_th, ob_om, ob_d, ob_i, ob_init, phase, opening, j, latch_count, touched, slot, x_i,
                    track_count, prev_imp, r_active, r_opening, r_ohmic, r_supply, r_tfirst, r_tsecond, r_tstart,
                    r_prev_lift, r_prev_t, r_prev_i, r_max_err, r_sq_err, r_n_err, r_landing, pending, pending_open,
                    open_to_close, close_to_open, missed_count, late_close_count, sch, lock_slot, lead, lock_rpm,
                    lock_ver, kind, ver, b_rows, b_ext, b_off, b_n, b_npre, b_lead_o, b_lead_c, b_speed, keys,
                    key_n, out, flags, log, n_log, counters, next_due):
        """One DriverCore step (module doc); returns STEP_DONE, or STEP_FALLBACK / STEP_LOG_FULL with
        nothing changed.  Array arguments are DriverCore's own state, updated in place; ``out`` rows
        (OUT_*) receive this step's reference and output, ``flags`` rows (FL_*) scratch flags."""
        n = th_m.shape[0]
        if fingerprint == 0:
            return STEP_DONE
        dt = C[C_DT]
        r, seat = C[C_R], C[C_SEAT]
        # -- checks: anything the numpy path must do, before any change -------------------
        if not (t < next_due) or not (rpm > 0.0) or not math.isfinite(crank) or not math.isfinite(rpm):
            return STEP_FALLBACK
        if n_log[0] + 3 * n > log.shape[0]:
            return STEP_LOG_FULL
        confirm = int(C[C_CONFIRM])
        for i in range(n):
            if not (math.isfinite(th_m[i]) and math.isfinite(i_m[i])) or pfault[i] != C[C_NOFAULT]:
                return STEP_FALLBACK
            if abs(i_m[i]) > C[C_OC]:
                return STEP_FALLBACK                        # over-current trip
            if phase[i] != IDLE:
                if imp_count[i] > prev_imp[i] and abs(imp_v[i]) > C[C_HARD]:
                    return STEP_FALLBACK                    # hard landing
                jj = j[i] + 1
                target = at_stop[i] if opening[i] else seated[i]
                lc = latch_count[i] + 1 if (target and jj > 0) else 0
                if lc < confirm and jj >= b_n[slot[i]] + int(C[C_TIMEOUT]):
                    return STEP_FALLBACK                    # missed landing
                if track_count[i] + 1 >= C[C_DEBOUNCE]:
                    return STEP_FALLBACK                    # a tracking trip is possible
        counters[0] += 1
        ref_th, ref_om, ref_cur, ref_vol = out[OUT_REF_TH], out[OUT_REF_OM], out[OUT_REF_CUR], out[OUT_REF_VOL]
        ref_lift, ref_ext, i_refs, v_out, lift_hat = (out[OUT_REF_LIFT], out[OUT_REF_EXT], out[OUT_IREF],
                                                     out[OUT_V], out[OUT_LIFT_HAT])
        new_imp, fb, zero_i, transit, can_v = (flags[FL_NEW_IMP], flags[FL_FB], flags[FL_ZERO], flags[FL_TRANSIT],
                                               flags[FL_CAN])
        # -- measure + observe -----------------------------------------------------------
        for i in range(n):
            new_imp[i] = imp_count[i] > prev_imp[i]
            prev_imp[i] = imp_count[i]
            v_app = volt[i] if math.isfinite(volt[i]) else 0.0
            if not ob_init[i]:
                ob_th[i], ob_om[i], ob_d[i], ob_i[i] = th_m[i], 0.0, 0.0, i_m[i]
                ob_init[i] = True
            if not (seated[i] or at_stop[i]):     # (a latched valve's estimate is pinned below)
                th_p, om_p, _ = predict(ob_th[i], ob_om[i], ob_d[i], ob_i[i], v_app, dt, P, None)
                e = th_m[i] - th_p
                ob_th[i] = th_p + C[C_L0] * e
                ob_om[i] = om_p + C[C_L1] * e
                if C[C_DIST] != 0.0:
                    ob_d[i] = ob_d[i] + C[C_L2] * e
            if C[C_ALPHA] < 1.0:
                ob_i[i] = ob_i[i] + C[C_ALPHA] * (i_m[i] - ob_i[i])
            else:
                ob_i[i] = i_m[i]
            if seated[i]:
                ob_th[i], ob_om[i], ob_d[i] = C[C_SEAT], 0.0, 0.0
            if at_stop[i]:
                ob_th[i], ob_om[i], ob_d[i] = C[C_STOP], 0.0, 0.0
            lift_hat[i] = lift_of(ob_th[i], r, seat)
        # -- advance: transitions in progress -------------------------------------------
        for i in range(n):
            if phase[i] == IDLE:
                continue
            j[i] += 1
            if new_imp[i]:
                touched[i] = True
            jj = j[i]
            nrow = b_n[slot[i]]
            if phase[i] == PRECHARGE and jj >= 0:
                phase[i] = TRACK
            if phase[i] == TRACK and jj >= nrow:
                phase[i] = LANDING
            target = at_stop[i] if opening[i] else seated[i]
            latch_count[i] = latch_count[i] + 1 if (target and jj > 0) else 0
            if latch_count[i] >= confirm:
                # finish: the recorder's metrics and the landing velocity (else the observer's)
                land = r_landing[i]
                if not math.isfinite(land):
                    land = abs(ob_om[i] * r)
                r_active[i] = False
                k = n_log[0]
                log[k, 0], log[k, 1], log[k, 2], log[k, 3], log[k, 4] = LOG_FINISH, i, t, 1.0, land
                log[k, 5] = r_tsecond[i] - r_tfirst[i]
                log[k, 6], log[k, 7], log[k, 8], log[k, 9], log[k, 10] = (r_ohmic[i], r_supply[i], r_max_err[i],
                                                                           r_sq_err[i], r_n_err[i])
                log[k, 11] = 1.0 if opening[i] else 0.0
                n_log[0] = k + 1
                phase[i] = IDLE
                slot[i] = -1
        # -- reference: the plan's sample (track), its first (precharge) or last (landing) -----
        for i in range(n):
            ref_th[i], ref_om[i], ref_cur[i], ref_vol[i], ref_lift[i], ref_ext[i] = (ob_th[i], 0.0, 0.0, 0.0,
                                                                                     lift_hat[i], 0.0)
            fb[i] = zero_i[i] = False
            ph = phase[i]
            if ph == IDLE:
                continue
            s = slot[i]
            row = b_off[s] + min(max(j[i], 0), b_n[s] - 1)
            if ph == TRACK:
                ref_th[i], ref_om[i], ref_lift[i] = b_rows[row, 0], b_rows[row, 1], b_rows[row, 3]
                ref_cur[i], ref_vol[i] = b_rows[row, 4], b_rows[row, 5]
                ref_ext[i] = b_ext[row]
                fb[i] = True
                continue
            ref_th[i], ref_lift[i] = b_rows[row, 0], b_rows[row, 3]
            if ph == LANDING:
                if touched[i] or abs(ob_th[i]) > C[C_HUMP]:
                    zero_i[i] = True
                else:
                    fb[i] = True
        # -- supervise: the tracking count (no trip can happen here: checked above) ----------
        for i in range(n):
            bad = phase[i] == TRACK and abs(ref_lift[i] - lift_hat[i]) > C[C_TOL]
            track_count[i] = track_count[i] + 1 if bad else 0
        # -- schedule: the plan lock of each pending event, then the crank-angle decision ----
        can_all = True
        for i in range(n):
            kk = kind[i]
            no, nc = key_n[2 * kk], key_n[2 * kk + 1]
            can_v[i] = (no > 0 and b_speed[keys[2 * kk, no - 1]] >= rpm
                        and nc > 0 and b_speed[keys[2 * kk + 1, nc - 1]] >= rpm)
            if not can_v[i]:
                can_all = False
            if lock_rpm[i] < rpm or lock_ver[i] < 0:
                key = 2 * kk + (0 if pending_open[i] else 1)
                s = -1
                for q in range(key_n[key]):
                    if b_speed[keys[key, q]] >= rpm:
                        s = keys[key, q]
                        break
                if s < 0 and not pending_open[i] and key_n[key] > 0:
                    s = keys[key, key_n[key] - 1]          # closing: the fastest plan
                lock_slot[i] = s
                if s >= 0:
                    lead[i] = b_lead_o[s] if pending_open[i] else b_lead_c[s]
                    lock_rpm[i] = b_speed[s]
                else:
                    lead[i] = np.nan
                    lock_rpm[i] = -1.0
                lock_ver[i] = ver
        if not can_all:
            counters[1] += 1
        c = crank % 720.0
        d = (c - sch[1] + 360.0) % 720.0 - 360.0
        if d >= 0.0:
            sch[0] += d
            sch[1] = c
        a = sch[0]
        rate = 6.0 * rpm
        half = 0.5 * rate * dt
        max_late = C[C_MAXLATE]
        for i in range(n):
            ld = lead[i]
            has_plan = math.isfinite(ld)
            start = pending[i] - (ld if has_plan else 0.0) * rate
            if not a >= start - half:
                continue
            late = a - start
            idle = phase[i] == IDLE
            if pending_open[i]:
                ok = can_v[i]
                if idle and seated[i] and has_plan and ok and late <= max_late:
                    opening_now = True
                elif (late > max_late) or not has_plan or not ok:
                    # missed: the valve stays closed, the next cycle's opening is pending
                    missed_count[i] += 1
                    k = n_log[0]
                    log[k, 0], log[k, 1], log[k, 2], log[k, 3], log[k, 4] = (LOG_MISS, i, t, pending[i] % 720.0,
                                                                             1.0 if ok else 0.0)
                    n_log[0] = k + 1
                    pending[i] += 720.0
                    lock_slot[i], lead[i], lock_rpm[i], lock_ver[i] = -1, np.nan, -1.0, -1
                    continue
                else:
                    continue
            else:
                if not (idle and at_stop[i] and has_plan):
                    continue
                opening_now = False
                if late > max_late:
                    late_close_count[i] += 1
            # begin the transition with the locked plan
            s = lock_slot[i]
            k = n_log[0]
            log[k, 0], log[k, 1], log[k, 2], log[k, 3], log[k, 4] = (LOG_BEGIN, i, t, 1.0 if opening_now else 0.0,
                                                                     pending[i] % 720.0)
            log[k, 5], log[k, 6], log[k, 7], log[k, 8], log[k, 9] = max(late, 0.0), crank, rpm, cycle, s
            n_log[0] = k + 1
            if opening_now:
                pending[i] += open_to_close[i]
                pending_open[i] = False
            else:
                pending[i] += close_to_open[i]
                pending_open[i] = True
            phase[i] = PRECHARGE
            opening[i] = opening_now
            slot[i] = s
            j[i] = -b_npre[s]
            if b_npre[s] == 0:
                phase[i] = TRACK
                row = b_off[s]           # no precharge: the plan's sample 0 now (not yet a tracked one)
                ref_th[i], ref_om[i], ref_lift[i] = b_rows[row, 0], b_rows[row, 1], b_rows[row, 3]
                ref_cur[i], ref_vol[i] = b_rows[row, 4], b_rows[row, 5]
                fb[i] = True
            latch_count[i] = 0
            touched[i] = False
            x_i[i] = 0.0
            r_active[i], r_opening[i] = True, opening_now
            r_ohmic[i] = r_supply[i] = 0.0
            r_tfirst[i] = r_tsecond[i] = np.nan
            r_tstart[i], r_prev_lift[i], r_prev_t[i], r_prev_i[i] = t, lift_of(th_m[i], r, seat), t, i_m[i]
            r_max_err[i] = r_sq_err[i] = 0.0
            r_n_err[i] = 0
            r_landing[i] = np.nan
            lock_slot[i], lead[i], lock_rpm[i], lock_ver[i] = -1, np.nan, -1.0, -1
        # -- control ------------------------------------------------------------------------
        any_transit = False
        for i in range(n):
            transit[i] = phase[i] != IDLE
            any_transit = any_transit or transit[i]
        bus = C[C_BUS]
        for i in range(n):
            if not transit[i]:
                x_i[i] = 0.0
                i_refs[i] = v_out[i] = 0.0
                continue
            kf_hat = eq.torque_factor_fast(ob_th[i], P)
            kf_ref = eq.torque_factor_fast(ref_th[i], P)
            v, i_ref, i_ff, x_next = tracking_law(kf_hat, kf_ref, ref_th[i], ref_om[i], ref_cur[i], ref_vol[i],
                                                  ob_th[i], ob_om[i], ob_d[i] - ref_ext[i], i_m[i], x_i[i], fb[i],
                                                  None, None, K, P)
            x_i[i] = x_next
            if phase[i] == PRECHARGE:
                s = slot[i]
                i0 = b_rows[b_off[s], 4]
                rem = max(-j[i], 1) * dt
                vv = eq.coil_voltage(0.0, 0.0, i0, C[C_L] * (i0 - i_m[i]) / rem, P)
                v = min(max(vv, -bus), bus)
                i_ref = i0
                x_i[i] = 0.0
            if zero_i[i]:     # current loop to zero (P only)
                v = min(max(-C[C_KPI] * i_m[i], -bus), bus)
                i_ref = 0.0
                x_i[i] = 0.0
            i_refs[i], v_out[i] = i_ref, v
        # -- record: the event metrics of the transitions in progress ------------------------
        lo_lvl, hi_lvl = C[C_LO], C[C_HI]
        for i in range(n):
            if not r_active[i]:
                continue
            y1, y0 = lift_of(th_m[i], r, seat), r_prev_lift[i]
            i1, i0 = i_m[i], r_prev_i[i]
            t0 = r_prev_t[i]
            h = t - t0
            vi = volt[i] if math.isfinite(volt[i]) else 0.0
            r_ohmic[i] += ohmic_increment(C[C_REC_R], h, i0, i1)
            if C[C_SINGLE] != 0.0:
                sg = C[C_SIGN]
                dd = duty(sg * vi, -C[C_VCLAMP], C[C_VBUS])
                r_supply[i] += h * (bus_coefficient(True, dd, vi, C[C_VBUS], sg) * (sg * (0.5 * (abs(i1) + abs(i0)))))
            else:
                r_supply[i] += h * (vi * (0.5 * (i1 + i0)))
            op = r_opening[i]
            first, second = (lo_lvl, hi_lvl) if op else (hi_lvl, lo_lvl)
            if r_tfirst[i] != r_tfirst[i]:
                r_tfirst[i] = crossing_c(y0, y1, first, t0, t, op)
            if r_tfirst[i] == r_tfirst[i] and r_tsecond[i] != r_tsecond[i]:
                r_tsecond[i] = crossing_c(y0, y1, second, t0, t, op)
            r_prev_lift[i], r_prev_i[i], r_prev_t[i] = y1, i1, t
            err = ref_lift[i] - y1
            r_max_err[i] = max(r_max_err[i], abs(err))
            r_sq_err[i] += err * err
            r_n_err[i] += 1
            if new_imp[i] and not math.isnan(imp_v[i]) and math.isnan(r_landing[i]):
                r_landing[i] = imp_v[i]
        return STEP_DONE

    return driver_step


driver_step = _build(FINGERPRINT) if available() else None
__all__ = ['available', 'driver_step']
