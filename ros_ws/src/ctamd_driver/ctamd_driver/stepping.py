"""The Python side of DriverCore's compiled step: plans as arrays, arguments, per-event work.

:class:`PlanBank` lays every plan the store holds (and any plan a valve still
uses) out as arrays — one table of rows, per plan its offset, length,
precharge steps and leads, per (kind, direction) its plans by speed — rebuilt
when the store changes.  :class:`CompiledStep` gathers DriverCore's state for
:func:`ctamd_driver.compiled.driver_step`, keeps the plan of each valve in
step between the kernel's slots and DriverCore's Plan objects, and turns the
kernel's log (starts, finishes, skipped openings) into what DriverCore's
Python stages do per event: the recorder's labels, EventMetrics, counters and
log lines.
"""
from __future__ import annotations

import math

import numpy as np

from . import compiled as ck
from .events import EventMetrics, start_labels
from .timing import DIRECTIONS, KINDS


class PlanBank:
    def __init__(self, store, extra, precharge_steps, dt):
        plans, seen = [], set()
        for p in [p for k in KINDS for d in DIRECTIONS for p in store.plans(k, d)] + [p for p in extra if p]:
            if id(p) not in seen:
                seen.add(id(p))
                plans.append(p)
        self.version = store.version
        self.plans = plans
        self.slot_of = {id(p): s for s, p in enumerate(plans)}
        m = max(len(plans), 1)
        self.off = np.zeros(m, np.int64)
        self.n = np.ones(m, np.int64)
        self.npre = np.zeros(m, np.int64)
        self.lead_o = np.full(m, np.nan)
        self.lead_c = np.full(m, np.nan)
        self.speed = np.full(m, -1.0)
        rows, ext, k = [], [], 0
        for s, p in enumerate(plans):
            npre = precharge_steps(p)
            self.off[s], self.n[s], self.npre[s] = k, p.n_samples, npre
            self.lead_o[s] = p.lead_open + npre * dt
            self.lead_c[s] = p.lead_close + npre * dt
            self.speed[s] = p.engine_speed_rpm
            rows.append(p.table)
            ext.append(p.ext_torque if p.ext_torque is not None else np.zeros(p.n_samples))
            k += p.n_samples
        self.rows = np.ascontiguousarray(np.concatenate(rows)) if rows else np.zeros((1, 6))
        self.ext = np.ascontiguousarray(np.concatenate(ext)) if ext else np.zeros(1)
        per_key = [store.plans(kd, d) for kd in KINDS for d in DIRECTIONS]
        self.keys = np.full((4, max(1, max(len(x) for x in per_key))), -1, np.int64)
        self.key_n = np.zeros(4, np.int64)
        for q, lst in enumerate(per_key):
            self.key_n[q] = len(lst)
            self.keys[q, :len(lst)] = [self.slot_of[id(p)] for p in lst]

    def slot(self, plan) -> int:
        return -1 if plan is None else self.slot_of.get(id(plan), -2)

    def plan(self, s):
        return self.plans[s] if s >= 0 else None


class CompiledStep:
    """DriverCore's compiled step (see ctamd_driver.compiled); one per DriverCore."""

    def __init__(self, core):
        self.core = c = core
        n = c.n
        cfg, sup, ctl, obs = c.cfg, c.supervisor.params, c.controller, c.observer
        C = np.zeros(ck.C_SIZE)
        C[ck.C_DT], C[ck.C_R], C[ck.C_SEAT], C[ck.C_STOP] = c.dt, c.fm.r, c.fm.seat, c.fm.stop
        C[ck.C_HUMP], C[ck.C_CONFIRM], C[ck.C_TIMEOUT] = c.hump_m, cfg.latch_confirm_steps, c._timeout_steps
        C[ck.C_OC], C[ck.C_HARD], C[ck.C_TOL] = sup.overcurrent_a, sup.hard_landing_velocity, sup.tracking_tol_m
        C[ck.C_DEBOUNCE], C[ck.C_MAXLATE] = sup.tracking_debounce_steps, cfg.timing.max_late_deg
        C[ck.C_BUS], C[ck.C_KPI], C[ck.C_L] = c.drive.bus_voltage, ctl.kp_i, c.fm.L
        C[ck.C_ALPHA], C[ck.C_DIST] = obs.alpha_i, 1.0 if obs.disturbance else 0.0
        C[ck.C_L0], C[ck.C_L1], C[ck.C_L2] = obs.L
        rec = c.recorder
        C[ck.C_LO], C[ck.C_HI] = (0.05 * rec.metrics.full_lift, 0.95 * rec.metrics.full_lift)
        C[ck.C_REC_R], C[ck.C_SINGLE] = rec.metrics.R, 1.0 if rec.metrics.drive.topology == 'single_switch' else 0.0
        C[ck.C_VBUS], C[ck.C_VCLAMP] = rec.metrics.drive.bus_voltage, rec.metrics.drive.clamp_voltage
        C[ck.C_SIGN], C[ck.C_NOFAULT] = rec.metrics.drive.current_sign, c.supervisor.no_plant_fault
        self.C = C
        self.K = np.array(ctl.K, dtype=float)
        self.P = np.asarray(c.fm.torque_maps.P, dtype=float)
        self.kind = np.array([KINDS.index(k) for k in c.kinds], np.int64)
        self.slot = np.full(n, -1, np.int64)
        self.lock_slot = np.full(n, -1, np.int64)
        self.prev_imp = np.zeros(n, np.int64)
        self.out = np.zeros((ck.OUT_ROWS, n))
        self.flags = np.zeros((ck.FL_ROWS, n), dtype=bool)
        self.log = np.zeros((max(64, 8 * n), ck.LOG_WIDTH))
        self.n_log = np.zeros(1, np.int64)
        self.counters = np.zeros(2, np.int64)
        self.sch = np.zeros(2)
        self.bank = None
        self.owner = 'python'        # whose plan references are current: 'python' (Plan lists) or 'kernel' (slots)
        self.steps = 0               # steps done by the kernel
        self._args = None
        self._i_m = np.zeros(n)      # the measured current of the last step (DriverCore.state)

    # -- when the kernel may run -------------------------------------------------------
    def usable(self) -> bool:
        """The state allows the compiled step (the per-step checks are the kernel's)."""
        c, sup = self.core, self.core.supervisor
        return (ck.available() and c.fm.fast and c.enabled and not c.learning and c.scheduler.unwrapped is not None
                and c.prev_impacts is not None and not sup.global_faults and not sup.faults.any()
                and not sup._nan_count.any() and not c.safe_close.any())

    # -- plan references -----------------------------------------------------------------
    def _ensure_bank(self):
        c = self.core
        b = self.bank
        if b is not None and b.version == c.store.version:
            return
        old = b
        extra = list(c.plan) + list(c._lock) if self.owner == 'python' else (
            [old.plan(s) for s in self.slot] + [old.plan(s) for s in self.lock_slot])
        plans_before = (list(c.plan), list(c._lock)) if self.owner == 'python' else (
            [old.plan(s) for s in self.slot], [old.plan(s) for s in self.lock_slot])
        self.bank = b = PlanBank(c.store, extra, c._precharge_steps, c.dt)
        self.slot[:] = [b.slot(p) for p in plans_before[0]]
        self.lock_slot[:] = [b.slot(p) for p in plans_before[1]]
        self._args = None

    def to_kernel(self):
        c = self.core
        self._ensure_bank()
        if c.store.version != c._lock_store_ver:
            # DriverCore._selection's rule: new plans re-lock the valves that had none
            c._lock_ver[~np.isfinite(c._lead)] = -1
            c._lock_store_ver = c.store.version
        if self.owner == 'python':
            b = self.bank
            self.slot[:] = [b.slot(p) for p in c.plan]
            self.lock_slot[:] = [b.slot(p) for p in c._lock]
            if (self.slot == -2).any() or (self.lock_slot == -2).any():   # a plan the bank lacks
                self.bank = None
                self._ensure_bank()
            sc = c.scheduler
            self.sch[:] = sc.unwrapped, sc._last_crank
            self.owner = 'kernel'
            self._args = None
        if c.prev_impacts is not self.prev_imp:
            self.prev_imp[:] = c.prev_impacts
            c.prev_impacts = self.prev_imp

    def to_python(self):
        """Before a numpy-path step: DriverCore's Plan references and scheduler scalars from the kernel's."""
        if self.owner != 'kernel':
            return
        c, b = self.core, self.bank
        c._lock = [b.plan(s) for s in self.lock_slot]
        c.plan = [b.plan(s) for s in self.slot]
        c.scheduler.unwrapped, c.scheduler._last_crank = float(self.sch[0]), float(self.sch[1])
        self.owner = 'python'
        self._args = None

    # -- the kernel's arguments --------------------------------------------------------
    def state_args(self):
        """DriverCore's arrays the kernel updates in place (fetched again after a numpy-path step,
        which replaces some of them)."""
        if self._args is not None:
            return self._args
        c, b = self.core, self.bank
        ob, rec, m, sc = c.observer, c.recorder, c.recorder.metrics, c.scheduler
        for name in ('theta', 'omega', 'dist', 'current'):
            setattr(ob, name, np.ascontiguousarray(getattr(ob, name), dtype=float))
        c.controller.x_i = np.ascontiguousarray(c.controller.x_i, dtype=float)
        sc.pending = np.ascontiguousarray(sc.pending, dtype=float)
        sc.pending_open = np.ascontiguousarray(sc.pending_open, dtype=bool)
        c.supervisor._track_count = np.ascontiguousarray(c.supervisor._track_count, dtype=np.int64)
        for name in ('phase', 'j', 'latch_count'):
            setattr(c, name, np.ascontiguousarray(getattr(c, name), dtype=np.int64))
        c._lock_ver = np.ascontiguousarray(c._lock_ver, dtype=np.int64)
        rec.n_err = np.ascontiguousarray(rec.n_err, dtype=np.int64)
        self._args = (
            ob.theta, ob.omega, ob.dist, ob.current, ob.initialised, c.phase, c.opening, c.j, c.latch_count,
            c.touched, self.slot, c.controller.x_i, c.supervisor._track_count, self.prev_imp,
            m.active, m.opening, m.ohmic, m.supply, m.t_first, m.t_second, m.t_start, m.prev_lift, m.prev_t,
            m.prev_i, rec.max_err, rec.sq_err, rec.n_err, rec.landing,
            sc.pending, sc.pending_open, sc.open_to_close, sc.close_to_open, sc.missed_count, sc.late_close_count,
            self.sch, self.lock_slot, c._lead, c._lock_rpm, c._lock_ver, self.kind, int(c.store.version),
            b.rows, b.ext, b.off, b.n, b.npre, b.lead_o, b.lead_c, b.speed, b.keys, b.key_n,
            self.out, self.flags, self.log, self.n_log, self.counters)
        return self._args

    def step(self, t, th_m, i_m, seated, at_stop, volt, pfault, imp_count, imp_v, crank, rpm, cycle) -> int:
        """One compiled step on measurement arrays; returns the kernel's status."""
        c = self.core
        self.to_kernel()
        self._i_m = i_m
        st = ck.driver_step(self.C, self.K, self.P, t, th_m, i_m, seated, at_stop, volt, pfault, imp_count, imp_v,
                            crank, rpm, cycle, *self.state_args(), c.throttle.next_due)
        return st

    # -- per-event work ----------------------------------------------------------------
    def drain(self):
        """The kernel's log: recorder labels of started transitions, EventMetrics of finished ones,
        skipped openings, counters (what DriverCore's _begin / _finish / _schedule do in Python)."""
        c = self.core
        k = int(self.n_log[0])
        cnt = self.counters
        if cnt[0] or cnt[1]:
            c.counters['steps'] += int(cnt[0])
            c.counters['no_covering_plan_steps'] += int(cnt[1])
            self.steps += int(cnt[0])
            cnt[:] = 0
        if not k:
            return
        rows = self.log[:k].tolist()
        self.n_log[0] = 0
        b, rec, lim = self.bank, c.recorder, c.limits
        max_late = c.cfg.timing.max_late_deg
        for row in rows:
            kind, i, t = row[0], int(row[1]), row[2]
            if kind == ck.LOG_BEGIN:
                opening, ev_deg, late, crank, rpm, cycle, s = (row[3] != 0.0, row[4], row[5], row[6], row[7],
                                                               int(row[8]), int(row[9]))
                plan = b.plans[s]
                c.plan[i] = plan
                c.safe_close[i] = False
                if not opening and late > max_late:
                    c.counters['late_closings'] += 1
                rec.info[i] = dict(method=plan.method, plan_speed_rpm=plan.engine_speed_rpm, engine_cycle=cycle,
                                   engine_speed_rpm=rpm, crank_angle_start_deg=crank, event_angle_deg=ev_deg,
                                   late_deg=late, t_5_95_limit=lim.t_5_95(rpm) if rpm > 0 else float('nan'),
                                   landing_velocity_limit=lim.landing_velocity_max,
                                   planned_ohmic_loss=plan.ohmic_loss, safe_close=False, t_start=t)
            elif kind == ck.LOG_FINISH:
                self._finish(i, row)
            else:
                c.counters['missed_openings'] += 1
                why = 'no covering plan' if row[4] == 0.0 else 'not latched or late'
                c._throttled(f'openings skipped ({why})', t,
                             f'{c.names[i]}: opening at {row[3]:.1f} deg skipped ({why})', c.names[i])

    def _finish(self, i, row):
        """EventRecorder.finish + DriverCore._finish from a LOG_FINISH row."""
        c, rec = self.core, self.core.recorder
        t, completed, land, t595, ohmic, supply, max_err, sq_err, n_err = row[2:11]
        info = rec.info[i] or {}
        m = EventMetrics(
            valve_index=i, valve_name=rec.names[i], valve_kind=rec.kinds[i],
            direction='open' if row[11] != 0.0 else 'close',
            **start_labels(info), t_end=float(t), t_5_95=t595, landing_velocity=land,
            ohmic_loss=ohmic, supply_energy=supply, max_tracking_error=max_err, completed=bool(completed), safe_close=False, note='',
            rms_tracking_error=math.sqrt(sq_err / n_err) if n_err else float('nan'))
        rec.info[i] = None
        c.plan[i] = None
        c.events.append(m)
        ok = m.within_limits
        if not ok:
            c._throttled('outside the limits', t, f'{m.valve_name} {m.direction}: outside the limits (5-95 '
                         f'{m.t_5_95 * 1e3:.3f} ms, landing {m.landing_velocity:.3f} m/s) {m.note}', m.valve_name)
        c.counters['events'] += 1
        c.counters['events_within_limits'] += int(ok)

    def state(self, step, t, seated, at_stop) -> dict:
        """DriverCore.state (the controller_state() fields) of the kernel's last step (copies)."""
        c, o = self.core, self.out
        return dict(step=step, time=t, reference_lift=o[ck.OUT_REF_LIFT].copy(), feedback_lift=o[ck.OUT_LIFT_HAT].copy(),
                    reference_velocity=o[ck.OUT_REF_OM].copy(), feedback_velocity=c.observer.omega.copy(),
                    reference_current=o[ck.OUT_IREF].copy(), feedback_current=self._i_m.copy(),
                    output_voltage=o[ck.OUT_V].copy(), transit=self.flags[ck.FL_TRANSIT].copy(),
                    faulted=np.zeros(c.n, dtype=bool), seated=seated, at_stop=at_stop,
                    disturbance=c.observer.dist.copy())
