"""DriverCore: scheduler + observer + controller + learning + supervisor + event metrics.

One instance drives every valve of an engine.  The node and the in-process
tests use the same API::

    core = DriverCore(valve_names, suite, DriverConfig(...))
    core.add_plan(plan)                       # validated; PlanError on bad plans
    core.set_speed_command(rpm)               # engine-speed command (validated)
    v = core.step(measurement, engine)        # -> voltage per valve, same order
    core.pop_events()                         # finished transitions (EventMetrics)
    core.controller_state()                   # ControllerState fields of the last step
    core.plan_requests(now, available)        # (kind, direction, rpm) to ask the planner for
    core.health(), core.status()              # for /diagnostics

``measurement`` is anything with the ActuatorState fields as attributes
(step, time, theta_m, current, lift, voltage, seated, at_stop, fault,
last_impact_velocity, impact_count) — ctamd_sim's Measurement is one;
``engine`` anything with crank_angle_deg, speed_rpm, cycle and (optionally)
step; when omitted the measurement's own crank fields are used.

Per valve the driver is in one of the ControllerState modes: latched closed,
opening, latched open, closing, fault, disabled.  A transition runs through
*precharge* (the coil current is brought to the plan's starting current while
the valve still rests — the planner's trajectory starts, at t = 0, with the
current already there; ramping it takes L·|I₀|/V and moves the valve by only
micrometres), *track* (the plan, sample j at step j) and *landing* (after the
plan's last sample, until the contact flag holds for ``latch_confirm_steps``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ctamd_model import SuiteParams
from ctamd_model.equations import coil_voltage
from ctamd_runtime.speed import speed_command_error

from .config import DriverConfig
from .controller import IterativeLearning, TrackingController
from .events import EventMetrics, EventRecorder
from .fastmodel import FastModel, finite_or
from .log_throttle import LogThrottle
from .observer import StateObserver
from .plans import Plan, PlanError, PlanSample, PlanStore, ReplanPolicy
from .supervisor import Supervisor, fault_names
from .compiled import IDLE, LANDING, PRECHARGE, STEP_DONE, STEP_LOG_FULL, TRACK
from .compiled import available as compiled_available
from .stepping import CompiledStep
from .timing import EventScheduler, build_valve_timing, parse_valve_name



@dataclass
class EngineInput:
    crank_angle_deg: float
    speed_rpm: float
    cycle: int = 0
    step: int | None = None


# -- what one step's stages hand on (arrays per valve) -------------------------------
@dataclass(slots=True)
class _Sensed:
    """The measurement, validated (stage measure)."""
    t: float
    theta: np.ndarray            # rad, measured (NaN where the sensor failed)
    current: np.ndarray          # A, measured (NaN where the sensor failed)
    sensor_ok: np.ndarray        # angle and current finite
    all_ok: bool
    seated: np.ndarray
    at_stop: np.ndarray
    voltage: np.ndarray          # V the drive applied (NaN → 0)
    plant_fault: np.ndarray      # plant fault code per valve
    new_impact: np.ndarray       # a landing since the last step
    any_impact: bool
    impact_velocity: np.ndarray  # m/s where new_impact, else NaN


@dataclass(slots=True)
class _Estimate:
    """The observer's state (stage observe)."""
    theta: np.ndarray
    omega: np.ndarray
    disturbance: np.ndarray
    current: np.ndarray          # measured, the observer's where the sensor failed
    lift: np.ndarray             # from the estimated angle
    lift_meas: np.ndarray        # from the measured angle (the estimate's where NaN)


@dataclass(slots=True)
class _Reference:
    """Each valve's plan sample and how to control it (stage reference)."""
    theta: np.ndarray
    omega: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    lift: np.ndarray
    feedback: np.ndarray         # position feedback on
    track: np.ndarray            # following a plan sample (the tracking check applies)
    zero_current: np.ndarray     # landing past the hump: drive the current to zero
    ext_torque: np.ndarray | None = None   # N·m the plan counts on (None: no plan has any)
    ilc_u: np.ndarray | None = None        # learned feedforward current and its rate (learning on)
    ilc_du: np.ndarray | None = None

    def track_sample(self, i: int, smp: PlanSample):
        _, theta_m, omega_m, _, lift, current, voltage = smp       # (unpacked: this runs per valve and step)
        self.theta[i], self.omega[i], self.current[i], self.voltage[i], self.lift[i] = (
            theta_m, omega_m, current, voltage, lift)
        self.feedback[i] = True


class DriverCore:
    def __init__(self, valve_names, suite: SuiteParams = SuiteParams(), config: DriverConfig = DriverConfig()):
        # the generated messages' constants: the plant's "no fault" code and the controller modes
        # (imported here, not with the module, so the module imports without a ROS environment)
        from ctamd_interfaces.msg import ActuatorState, ControllerState
        self._modes = ControllerState
        self.names = list(valve_names)
        self.n = n = len(self.names)
        self.kinds = [parse_valve_name(v)[1] for v in self.names]
        self.suite, self.cfg = suite, config
        self.p, self.drive, self.limits = suite.actuator, suite.drive, suite.limits
        dt = self.dt = config.dt
        self.timings = build_valve_timing(self.names, config.timing)
        self.scheduler = EventScheduler(self.timings, config.timing)
        self.store = PlanStore(self.p, self.drive, self.limits, dt,
                               digest=suite.digest() if config.require_digest_match else '',
                               open_ref_fraction=config.timing.open_ref_fraction,
                               close_ref_fraction=config.timing.close_ref_fraction,
                               external_torque={('exhaust', 'open'): config.gas_force_peak * self.p.r})
        kinds_used = tuple(k for k in ('intake', 'exhaust') if k in self.kinds)
        self.policy = ReplanPolicy(self.store, config.replan_deadband_rpm, config.replan_deadband_frac,
                                   config.plan_request_timeout, config.plan_retry_min, config.plan_retry_max,
                                   config.prefetch_rpm, kinds_used)
        self.observer = StateObserver(self.p, n, dt, config.observer_bandwidth_hz, config.observer_disturbance)
        self.controller = TrackingController(self.p, self.drive, n, dt, config.gains)
        self.ilc = IterativeLearning(n, config.learning_gain, config.learning_lead_steps,
                                     config.learning_smooth_steps, config.learning_max_current)
        self.learning = bool(config.learning)
        self.supervisor = Supervisor(n, config.supervisor, self.drive.current_limit)
        self.recorder = EventRecorder(self.names, self.kinds, self.p.R, self.p.full_lift,
                                      single_switch=self.drive.topology == 'single_switch',
                                      bus_voltage=self.drive.bus_voltage, clamp_voltage=self.drive.clamp_voltage,
                                      current_sign=self.drive.current_sign)
        self.enabled = bool(config.start_enabled)
        self.is_exhaust = np.array([k == 'exhaust' for k in self.kinds])
        # per-valve transition state
        self.phase = np.full(n, IDLE)
        self.opening = np.zeros(n, dtype=bool)
        self.j = np.zeros(n, dtype=int)           # plan sample index (negative during precharge)
        self.n_pre = np.zeros(n, dtype=int)
        self.plan: list[Plan | None] = [None] * n
        self.safe_close = np.zeros(n, dtype=bool)          # current transition is a safe close
        self.safe_close_done = np.zeros(n, dtype=bool)     # one attempt per fault episode
        self.latch_count = np.zeros(n, dtype=int)
        self.touched = np.zeros(n, dtype=bool)            # an impact happened during this transition
        self.hump_m = math.radians(self.p.hump_e_deg) / self.p.pole_pairs
        self.prev_impacts = None
        self.speed_command = None
        self.events: list[EventMetrics] = []
        self.counters = {'steps': 0, 'rejected_plans': 0, 'rejected_speed_commands': 0,
                         'nan_states': 0, 'missed_openings': 0, 'late_closings': 0, 'events': 0,
                         'events_within_limits': 0, 'faults': 0, 'no_covering_plan_steps': 0}
        self.log: list[str] = []
        # lines that repeat every engine cycle: the first of a window of driver time, then a summary
        self.throttle = LogThrottle(window_s=2.0)
        self._dwell_warned: dict[tuple, float] = {}      # (kind, rpm) -> the dwell deg warned of
        self.state: dict = {}
        self.last_voltage = np.zeros(n)
        self._engine = None
        self.fm = FastModel(self.p)
        self._zeros = np.zeros(n)
        self._zeros_b = np.zeros(n, dtype=bool)
        self._zeros_i = np.zeros(n, dtype=int)
        self._no_fault = np.full(n, ActuatorState.FAULT_NONE, dtype=int)
        self._nan = np.full(n, np.nan)
        self._no_sel = (np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool))
        self._kind_key = None
        self._can_open_arr = np.zeros(n, dtype=bool)
        self._lock_list: list[Plan | None] = [None] * n       # plan of each valve's pending event
        self.compiled = None
        self._lead = np.full(n, np.nan)
        self._lock_rpm = np.full(n, -1.0)
        self._lock_ver = np.full(n, -1)
        self._lock_store_ver = -1
        self._timeout_steps = int(math.ceil(config.supervisor.landing_timeout_s / dt))
        self._last_seated = self._last_at_stop = None
        # the compiled step (None: numba missing or a table torque shape; the numpy path then)
        self.compiled = CompiledStep(self) if (compiled_available() and self.fm.fast) else None

    # -- inputs ----------------------------------------------------------------
    def add_plan(self, plan: Plan, prepared: bool = False) -> Plan:
        """Validate (unless ``prepared`` by store.prepare) and keep a plan; raises PlanError."""
        try:
            plan = self.store.insert(plan) if prepared else self.store.add(plan)
        except PlanError as e:
            self.reject_plan(plan.valve_kind, plan.direction, plan.engine_speed_rpm, e)
            raise
        self._check_dwell(plan.valve_kind, plan.engine_speed_rpm)
        return plan

    def reject_plan(self, kind, direction, rpm, error: Exception, counted_by_store: bool = True):
        """Count and log a plan that failed its checks (``counted_by_store``: the store has noted it)."""
        if not counted_by_store:
            self.store.note_rejected(error)
        self.counters['rejected_plans'] += 1
        self.log.append(f'plan rejected ({kind}/{direction} @ {rpm} rpm): {error}')

    def dwell_deg(self, kind: str, rpm: float) -> float:
        """Crank deg the valve rests at full lift between the covering plans at rpm (< 0: closings start late).

        = open→close spacing − (opening: half-lift → landed, incl. landing_allowance_s)
          − (closing: precharge + leaving the stop → half-lift).
        """
        po, pc = self.store.covering(kind, 'open', rpm), self.store.for_close(kind, rpm)[0]
        if po is None or pc is None:
            return float('nan')
        spacing = float(np.min(self.scheduler.open_to_close[np.array(self.kinds) == kind]))
        need_s = (po.duration - po.lead_open + self.cfg.landing_allowance_s
                  + pc.lead_close + self._precharge_steps(pc) * self.dt)
        return spacing - need_s * 6.0 * rpm

    def _check_dwell(self, kind, rpm):
        # Judge a speed once both of its own plans are in (the covering ones at rpm then): what
        # the store held when the first came (a slower speed's close plan) depends on arrival order.
        if kind not in self.kinds or not all(
                any(p.engine_speed_rpm == rpm for p in self.store.plans(kind, d)) for d in ('open', 'close')):
            return
        d = self.dwell_deg(kind, rpm)
        if math.isfinite(d) and d < 0 and self._dwell_warned.get((kind, rpm)) != round(d, 1):
            self._dwell_warned[(kind, rpm)] = round(d, 1)
            self.log.append(f'{kind} plans at {rpm:g} rpm do not fit the valve timing: closings will start up to '
                            f'{-d:.1f} crank deg late (widen the open-close spacing or shorten '
                            f'limits.max_total_crank_deg)')

    def set_speed_command(self, rpm) -> bool:
        why = speed_command_error(rpm, self.cfg.max_speed_rpm)
        if why:
            self.counters['rejected_speed_commands'] += 1
            self.log.append(f'engine-speed command rejected: {why}')
            return False
        self.speed_command = float(rpm)
        self.policy.set_target(float(rpm))
        return True

    def plan_requests(self, now: float, available: bool = True):
        if self.speed_command is None and self._engine is not None and self._engine.speed_rpm > 0:
            self.policy.set_target(self._engine.speed_rpm)
        return self.policy.due(now, available)

    def set_enabled(self, on: bool) -> str:
        self.enabled = bool(on)
        if on:
            return 'enabled: valve events run'
        return 'disabled: no opening starts; open valves still close on schedule, then all rest closed'

    def reset_faults(self) -> tuple[bool, str]:
        ok, msg = self.supervisor.reset()
        self._rearm()
        return ok, msg

    def _rearm(self):
        """After faults clear: idle valves are re-armed from their present contact (closed → next opening,
        open → next closing)."""
        self.safe_close_done[:] = False
        if self._last_seated is not None:
            idle = self.phase == IDLE
            self.scheduler.resync(idle & ~self._last_at_stop, closed=True)
            self.scheduler.resync(idle & self._last_at_stop, closed=False)
            for i in np.flatnonzero(idle).tolist():
                self._unlock(i)

    def check_stale(self, now: float) -> bool:
        """Wall-clock watchdog (call periodically): True when STALE_STATE newly tripped.

        From then on every valve is de-energised (the next answered state gets
        0 V everywhere); the node also publishes zero_command() at once.
        """
        tripped = self.supervisor.check_stale(now)
        if tripped:
            self.counters['faults'] += self.n
            self.log.append(self.supervisor.log[-1] + ' -> all valves de-energised')
        return tripped

    def zero_command(self) -> np.ndarray:
        return np.zeros(self.n)

    def _throttled(self, kind: str, t: float, line: str, subject: str):
        self.log.extend(self.throttle.note(kind, t, line, subject))

    def flush_log(self):
        """The pending summaries of throttled lines, now (at the end of a run)."""
        self.log.extend(self.throttle.flush(0.0, force=True))

    def pop_events(self) -> list[EventMetrics]:
        ev, self.events = self.events, []
        return ev

    # -- helpers -----------------------------------------------------------------
    def _precharge_steps(self, plan: Plan) -> int:
        """Steps to ramp the coil to the plan's starting current at precharge_voltage_fraction·bus."""
        if not self.cfg.precharge:
            return 0
        i0 = abs(plan.sample(0).current)
        if i0 < 0.5:
            return 0
        v = self.cfg.precharge_voltage_fraction * self.drive.bus_voltage
        return int(math.ceil(self.p.L * i0 / v / self.dt))

    def _begin(self, i, plan: Plan, opening: bool, t, lift, current, engine, event_deg, late, safe=False):
        self.phase[i] = PRECHARGE
        self.opening[i] = opening
        self.plan[i] = plan
        self.n_pre[i] = self._precharge_steps(plan)
        self.j[i] = -self.n_pre[i]
        if self.n_pre[i] == 0:
            self.phase[i] = TRACK
        self.safe_close[i] = safe
        self.latch_count[i] = 0
        self.touched[i] = False
        self.controller.reset(self._onehot(i))
        rpm = engine.speed_rpm
        self.recorder.start(i, t, lift, current, opening, method=plan.method, plan_speed_rpm=plan.engine_speed_rpm,
                            engine_cycle=engine.cycle, engine_speed_rpm=rpm, crank_angle_start_deg=engine.crank_angle_deg,
                            event_angle_deg=event_deg, late_deg=late,
                            t_5_95_limit=self.limits.t_5_95(rpm) if rpm > 0 else float('nan'),
                            landing_velocity_limit=self.limits.landing_velocity_max,
                            planned_ohmic_loss=plan.ohmic_loss, safe_close=safe)
        if self.learning:
            self.ilc.feedforward(i, plan.direction, id(plan), plan.n_samples)
            self.ilc.begin(i, plan.n_samples)

    def _finish(self, i, t, completed, landing_fallback, note=''):
        m = self.recorder.finish(i, t, completed, landing_fallback, note)
        plan = self.plan[i]
        if self.learning and plan is not None:
            self.ilc.end(i, plan.direction, id(plan), learn=completed and not self.supervisor.faulted()[i]
                         and not self.safe_close[i])
        self.phase[i] = IDLE
        self.plan[i] = None
        self.safe_close[i] = False
        self.events.append(m)
        if not m.within_limits:
            self._throttled('outside the limits', t, f'{m.valve_name} {m.direction}: outside the limits (5-95 '
                            f'{m.t_5_95 * 1e3:.3f} ms, landing {m.landing_velocity:.3f} m/s) {m.note}', m.valve_name)
        self.counters['events'] += 1
        self.counters['events_within_limits'] += int(m.within_limits)
        return m

    # -- the step ------------------------------------------------------------------
    def _selection(self, rpm):
        """Per-valve lead times, the plans they belong to, and whether openings may start.

        The plan of a valve's *pending* event is locked when the event becomes
        pending (the covering plan with the lowest speed at that moment), so a
        plan that arrives later cannot move an event's start angle into the past;
        the lock is re-chosen only when its plan stops covering the engine speed
        (the engine sped up) or the store changed and the valve had no plan.
        """
        dt = self.dt
        ver = self.store.version
        key = (rpm, ver)
        if self._kind_key != key:
            ok = {k: self.store.can_open(k, rpm) for k in set(self.kinds)}
            self._can_open_arr[:] = [ok[k] for k in self.kinds]
            self._kind_key = key
        can_open = self._can_open_arr
        # (re)lock where needed: no lock, or the locked plan no longer covers rpm
        need = (self._lock_rpm < rpm) | (self._lock_ver < 0)
        if ver != self._lock_store_ver:          # new plans: fill valves that had none
            need |= ~np.isfinite(self._lead)
            self._lock_store_ver = ver
        if need.any():
            pend_open = self.scheduler.pending_open
            for i in np.flatnonzero(need).tolist():
                kind = self.kinds[i]
                if pend_open[i]:
                    pl = self.store.covering(kind, 'open', rpm)
                    lead = pl.lead_open + self._precharge_steps(pl) * dt if pl is not None else np.nan
                else:
                    pl = self.store.for_close(kind, rpm)[0]
                    lead = pl.lead_close + self._precharge_steps(pl) * dt if pl is not None else np.nan
                self._lock[i] = pl
                self._lead[i] = lead
                self._lock_rpm[i] = pl.engine_speed_rpm if pl is not None else -1.0
                self._lock_ver[i] = ver
        lead_o = np.where(self.scheduler.pending_open, self._lead, np.nan)
        lead_c = np.where(self.scheduler.pending_open, np.nan, self._lead)
        return lead_o, lead_c, can_open

    @property
    def _lock(self) -> list:
        """The plan locked for each valve's pending event (the compiled step's, when it ran last)."""
        k = self.compiled
        if k is not None and k.owner == 'kernel':
            return [k.bank.plan(s) for s in k.lock_slot]
        return self._lock_list

    @_lock.setter
    def _lock(self, plans):
        self._lock_list = list(plans)

    def _unlock(self, i):
        self._lock[i] = None
        self._lead[i] = np.nan
        self._lock_rpm[i] = -1.0
        self._lock_ver[i] = -1

    def step(self, m, engine=None, now: float | None = None) -> np.ndarray:
        """Answer one measurement with the voltage of every valve for the next step.

        Stages, in order, each reading what the earlier ones left: measure (the
        sample, validated) → observe → advance (transitions in progress, landings)
        → reference (each valve's plan sample) → supervise (faults, aborts) →
        schedule (events that start now) → control → record.  They run compiled
        (ctamd_driver.compiled) unless the step needs the numpy path below, which
        is also the reference the compiled step is tested against.
        """
        if now is not None:
            self.supervisor.heartbeat(now)
        engine = self._engine_at(m, engine)
        k = self.compiled
        if k is not None and k.usable():
            seated = np.asarray(m.seated, dtype=bool)
            at_stop = np.asarray(m.at_stop, dtype=bool)
            i_m = np.asarray(m.current, dtype=float)
            fault = getattr(m, 'fault', None)
            st = k.step(float(m.time), np.asarray(m.theta_m, dtype=float), i_m, seated, at_stop,
                        np.asarray(m.voltage, dtype=float),
                        np.asarray(fault if fault is not None else self._no_fault, dtype=np.int64),
                        np.asarray(getattr(m, 'impact_count', self._zeros_i), dtype=np.int64),
                        np.asarray(m.last_impact_velocity, dtype=float), engine.crank_angle_deg, engine.speed_rpm,
                        int(engine.cycle))
            if st == STEP_LOG_FULL:
                k.drain()
                st = k.step(float(m.time), np.asarray(m.theta_m, dtype=float), i_m, seated, at_stop,
                            np.asarray(m.voltage, dtype=float),
                            np.asarray(fault if fault is not None else self._no_fault, dtype=np.int64),
                            np.asarray(getattr(m, 'impact_count', self._zeros_i), dtype=np.int64),
                            np.asarray(m.last_impact_velocity, dtype=float), engine.crank_angle_deg,
                            engine.speed_rpm, int(engine.cycle))
            if st == STEP_DONE:
                k.drain()
                self._last_seated, self._last_at_stop = seated, at_stop
                self.state = k.state(m.step, float(m.time), seated, at_stop)
                self.last_voltage = self.state['output_voltage']
                return self.last_voltage.copy()
        if k is not None:
            k.drain()
            k.to_python()
        return self.step_numpy(m, engine)

    def step_numpy(self, m, engine: EngineInput) -> np.ndarray:
        """The step on the numpy path (``engine``: _engine_at's)."""
        self.counters['steps'] += 1
        s = self._measure(m)
        if self.supervisor.global_faults and self.supervisor.check_recovery(
                (s.seated | s.at_stop) & (self.phase == IDLE), s.sensor_ok, s.plant_fault):
            self.log.append(self.supervisor.log[-1] + ' -> valve events resume')
            self._rearm()
        if s.t >= self.throttle.next_due:
            self.log.extend(self.throttle.flush(s.t))
        est = self._observe(s)
        self._advance(s, est)
        ref = self._reference(est)
        faulted, may = self._supervise(s, est, ref)
        self._schedule(s, est, ref, engine, faulted, may)
        v, i_ref, fb_current = self._control(est, ref, faulted, s.all_ok)
        self._record(m, s, est, ref, v, i_ref, fb_current, faulted)
        return v

    def _engine_at(self, m, engine) -> EngineInput:
        """The engine at this measurement's step: the crank extrapolated when the engine
        state lags by some steps; the last finite one when it is NaN."""
        if engine is None:
            engine = EngineInput(m.crank_angle_deg, m.speed_rpm, getattr(m, 'cycle', 0), m.step)
        crank, rpm = float(engine.crank_angle_deg), float(engine.speed_rpm)
        if not (math.isfinite(crank) and math.isfinite(rpm)):
            crank, rpm = (self._engine.crank_angle_deg, self._engine.speed_rpm) if self._engine else (0.0, 0.0)
        if engine.step is not None and m.step is not None and m.step != engine.step:
            crank = (crank + 6.0 * rpm * (int(m.step) - int(engine.step)) * self.dt) % 720.0
        self._engine = EngineInput(crank, rpm, engine.cycle, m.step)
        return self._engine

    def _measure(self, m) -> _Sensed:
        """The measurement as arrays: sensor validity, new impacts (impact_count rose)."""
        th_m = np.asarray(m.theta_m, dtype=float)
        i_m = np.asarray(m.current, dtype=float)
        sensor_ok = np.isfinite(th_m) & np.isfinite(i_m)
        all_ok = bool(sensor_ok.all())
        if not all_ok:
            self.counters['nan_states'] += 1
        seated = np.asarray(m.seated, dtype=bool)
        at_stop = np.asarray(m.at_stop, dtype=bool)
        plant_fault = np.asarray(m.fault if getattr(m, 'fault', None) is not None else self._no_fault, dtype=int)
        impacts = np.asarray(getattr(m, 'impact_count', self._zeros_i), dtype=np.int64)
        new_impact = self._zeros_b if self.prev_impacts is None else impacts > self.prev_impacts
        self.prev_impacts = impacts
        any_impact = bool(new_impact.any())
        impact_v = (np.where(new_impact, np.asarray(m.last_impact_velocity, dtype=float), np.nan) if any_impact
                    else self._nan)
        self._last_seated, self._last_at_stop = seated, at_stop
        return _Sensed(float(m.time), th_m, i_m, sensor_ok, all_ok, seated, at_stop, finite_or(m.voltage),
                       plant_fault, new_impact, any_impact, impact_v)

    def _observe(self, s: _Sensed) -> _Estimate:
        """Observer update; where a sensor gave NaN its estimate stands in."""
        fm = self.fm
        th_hat, om_hat, d_hat = self.observer.update(s.theta, s.current, s.voltage, s.seated, s.at_stop)
        i_f = s.current if s.all_ok else np.where(np.isfinite(s.current), s.current, self.observer.current)
        lift_hat = fm.lift(th_hat)
        lift_meas = fm.lift(s.theta) if s.all_ok else np.where(np.isfinite(s.theta), fm.lift(s.theta), lift_hat)
        return _Estimate(th_hat, om_hat, d_hat, i_f, lift_hat, lift_meas)

    def _advance(self, s: _Sensed, est: _Estimate):
        """Transitions in progress: next sample, precharge → track → landing, latch or missed landing."""
        phase, sup, r = self.phase, self.supervisor, self.fm.r
        transit_idx = np.flatnonzero(phase != IDLE)
        if not transit_idx.size:
            return
        self.j[transit_idx] += 1
        tmask = phase != IDLE
        if s.any_impact:
            hard = sup.report_landing(tmask & s.new_impact, s.impact_velocity)
            if hard.any():
                self.log.append(f'hard landing on {[self.names[i] for i in np.flatnonzero(hard)]}')
            self.touched |= tmask & s.new_impact
        for i in transit_idx.tolist():
            jj = self.j[i]
            nrow = self.plan[i].n_samples
            if phase[i] == PRECHARGE and jj >= 0:
                phase[i] = TRACK
            if phase[i] == TRACK and jj >= nrow:
                phase[i] = LANDING
            target = s.at_stop[i] if self.opening[i] else s.seated[i]
            self.latch_count[i] = self.latch_count[i] + 1 if (target and jj > 0) else 0
            if self.latch_count[i] >= self.cfg.latch_confirm_steps:
                self._finish(i, s.t, True, est.omega[i] * r)
            elif jj >= nrow + self._timeout_steps:
                sup.report_missed_landing(self._onehot(i))
                self._finish(i, s.t, False, est.omega[i] * r, note='missed landing')

    def _reference(self, est: _Estimate) -> _Reference:
        """Each valve in transit samples its plan: tracking the sample of this step, holding the
        first one during precharge and the last one while landing; idle valves hold their estimate."""
        n, phase = self.n, self.phase
        transit_idx = np.flatnonzero(phase != IDLE)
        ref = _Reference(est.theta.copy(), np.zeros(n), np.zeros(n), np.zeros(n), est.lift.copy(),
                         np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))
        if self.learning and transit_idx.size:
            ref.ilc_u, ref.ilc_du = np.zeros(n), np.zeros(n)
        for i in transit_idx.tolist():
            plan = self.plan[i]
            jj = int(self.j[i])
            smp = plan.sample(jj)
            if phase[i] == TRACK:
                ref.track_sample(i, smp)
                ref.track[i] = True
                if plan.ext_torque is not None:
                    if ref.ext_torque is None:
                        ref.ext_torque = np.zeros(n)
                    ref.ext_torque[i] = plan.ext_torque[jj]
                if ref.ilc_u is not None:
                    uu = self.ilc.u.get((i, plan.direction))
                    if uu is not None:
                        ref.ilc_u[i] = uu[jj]
                        ref.ilc_du[i] = (uu[min(jj + 1, uu.size - 1)] - uu[max(jj - 1, 0)]) / (2 * self.dt)
                continue
            ref.theta[i], ref.lift[i] = smp.theta_m, smp.lift
            if phase[i] == LANDING:
                if self.touched[i] or abs(est.theta[i]) > self.hump_m:
                    ref.zero_current[i] = True  # past the far hump or touched down: the cogging latches it
                else:
                    ref.feedback[i] = True      # short of the hump: the PD keeps pulling it towards the contact
        return ref

    def _supervise(self, s: _Sensed, est: _Estimate, ref: _Reference):
        """Per-step fault checks; transitions of newly faulted valves are aborted (a safe close
        survives only faults that still allow actuation).  Returns (faulted, may_actuate)."""
        sup = self.supervisor
        transit = self.phase != IDLE
        any_transit = bool(transit.any())
        err = np.where(ref.feedback, ref.lift - est.lift, 0.0) if any_transit else self._zeros
        was = sup.faulted()
        if sup.check_step(s.current, ref.track, err, s.sensor_ok, s.plant_fault) or sup.global_faults:
            faulted = sup.faulted()
        else:
            faulted = was
        newly = faulted & ~was
        may = sup.may_actuate()
        if newly.any():
            self.counters['faults'] += int(newly.sum())
            for i in np.flatnonzero(newly).tolist():
                self.log.append(f'{self.names[i]}: fault '
                                f'{fault_names(int(sup.faults[i]) | sup.global_faults)} -> de-energised')
        if any_transit and faulted.any():
            for i in np.flatnonzero(transit).tolist():
                if not faulted[i] or (self.safe_close[i] and may[i] and not newly[i]):
                    continue
                self._finish(i, s.t, False, est.omega[i] * self.fm.r, note='aborted: ' + sup.summary())
                ref.feedback[i] = ref.track[i] = False
        return faulted, may

    def _schedule(self, s: _Sensed, est: _Estimate, ref: _Reference, engine: EngineInput, faulted, may):
        """Start the events the crank has reached (and the safe close of faulted open valves)."""
        crank, rpm = engine.crank_angle_deg, engine.speed_rpm
        phase = self.phase
        if self.scheduler.unwrapped is None:
            self.scheduler.update_crank(crank)
            self.scheduler.resync(s.at_stop, closed=False)   # valves that start open close first
            for i in range(self.n):
                self._unlock(i)
        idle = phase == IDLE
        lead_o, lead_c, can_open = self._selection(rpm) if rpm > 0 else self._no_sel
        if not can_open.all():
            self.counters['no_covering_plan_steps'] += 1
        can = can_open & ~faulted if self.enabled else self._zeros_b
        ok_idle = idle & ~faulted
        dec = self.scheduler.step(crank, rpm if rpm > 0 else 1e-9, self.dt, lead_o, lead_c,
                                  ok_idle & s.seated, ok_idle & s.at_stop, can)
        started = []
        for i in np.flatnonzero(dec.missed_open).tolist():
            self._unlock(i)
            if faulted[i] or not self.enabled:
                continue
            self.counters['missed_openings'] += 1
            why = 'no covering plan' if not can_open[i] else 'not latched or late'
            self._throttled(f'openings skipped ({why})', s.t,
                            f'{self.names[i]}: opening at {dec.event_deg[i]:.1f} deg skipped ({why})', self.names[i])
        for i in np.flatnonzero(dec.start_open).tolist():
            self._begin(i, self._lock[i], True, s.t, est.lift_meas[i], est.current[i], engine, dec.event_deg[i],
                        dec.late_deg[i])
            self._unlock(i)
            started.append(i)
        for i in np.flatnonzero(dec.start_close).tolist():
            if dec.late_deg[i] > self.cfg.timing.max_late_deg:
                self.counters['late_closings'] += 1
            self._begin(i, self._lock[i], False, s.t, est.lift_meas[i], est.current[i], engine, dec.event_deg[i],
                        dec.late_deg[i])
            self._unlock(i)
            started.append(i)
        if faulted.any():       # safe close of faulted valves latched open
            for i in np.flatnonzero(faulted & may & s.at_stop & idle & ~self.safe_close_done).tolist():
                self.safe_close_done[i] = True
                pc = self.store.for_close(self.kinds[i], rpm if rpm > 0 else 1e9)[0]
                if pc is None:
                    self.log.append(f'{self.names[i]}: faulted open and no close plan: left latched open')
                    continue
                self.log.append(f'{self.names[i]}: safe close')
                self._begin(i, pc, False, s.t, est.lift_meas[i], est.current[i], engine, float('nan'), 0.0,
                            safe=True)
                self.scheduler.resync(self._onehot(i))
                self._unlock(i)
                started.append(i)
        for i in started:
            if phase[i] == TRACK:        # no precharge: the plan's sample 0 now
                ref.track_sample(i, self.plan[i].sample(0))

    def _control(self, est: _Estimate, ref: _Reference, faulted, all_ok: bool):
        """Voltages: the tracking controller, precharge ramps, a zero-current loop after touch-down,
        0 V for faulted valves (but a safe close).  Returns (voltage, current reference, ΔI or None)."""
        transit = self.phase != IDLE
        if not transit.any():
            self.controller.reset()
            return self._zeros.copy(), self._zeros, None
        fm, bus = self.fm, self.drive.bus_voltage
        # the observer sees the gas force a plan was made against as a disturbance, but the
        # plan's current already carries it: cancel only what the plan did not count on
        d_unplanned = est.disturbance if ref.ext_torque is None else est.disturbance - ref.ext_torque
        out = self.controller.compute(transit, ref.theta, ref.omega, ref.current, ref.voltage, est.theta,
                                      est.omega, d_unplanned, est.current, ref.ilc_u, ref.ilc_du, ref.feedback)
        v = out.voltage
        i_ref = out.current_ref
        pre = self.phase == PRECHARGE
        if pre.any():
            for i in np.flatnonzero(pre).tolist():
                i0 = self.plan[i].sample(0).current
                rem = max(int(-self.j[i]), 1) * self.dt
                # the coil equation at rest (ω = 0): R·I₀ + L·ΔI/Δt over the steps left
                vv = coil_voltage(0.0, 0.0, i0, fm.L * (i0 - est.current[i]) / rem, fm.Pv)
                v[i] = min(max(vv, -bus), bus)
                i_ref[i] = i0
            self.controller.reset(pre)
        zero_i = ref.zero_current
        if zero_i.any():   # current loop to zero (P only), no back-EMF or position terms
            v = np.where(zero_i, np.clip(-self.controller.kp_i * est.current, -bus, bus), v)
            i_ref = np.where(zero_i, 0.0, i_ref)
            self.controller.reset(zero_i)
        if faulted.any():
            v = np.where(~faulted | self.safe_close, v, 0.0)
        if not all_ok:
            v = np.where(np.isfinite(v), v, 0.0)
        return v, i_ref, out.feedback_current

    def _record(self, m, s: _Sensed, est: _Estimate, ref: _Reference, v, i_ref, fb_current, faulted):
        """Event metrics, the learning record of this step, the state for controller_state()."""
        transit = self.phase != IDLE
        self.recorder.update(s.t, est.lift_meas, ref.lift, est.current, s.voltage, s.impact_velocity)
        if self.learning and fb_current is not None:
            for i in np.flatnonzero(transit & (self.phase == TRACK)).tolist():
                self.ilc.record(i, int(self.j[i]), float(fb_current[i]))
        self.state = dict(step=m.step, time=s.t, reference_lift=ref.lift, feedback_lift=est.lift,
                          reference_velocity=ref.omega, feedback_velocity=est.omega, reference_current=i_ref,
                          feedback_current=est.current, output_voltage=v, transit=transit, faulted=faulted,
                          seated=s.seated, at_stop=s.at_stop, disturbance=est.disturbance)
        self.last_voltage = v

    def controller_state(self) -> dict:
        """The last step's ControllerState fields (SI units; velocities in m/s)."""
        s = self.state
        if not s:
            return {}
        r = self.fm.r
        transit, faulted = s['transit'], s['faulted']
        M = self._modes
        mode = np.where(s['seated'], M.MODE_LATCHED_CLOSED, np.where(s['at_stop'], M.MODE_LATCHED_OPEN, M.MODE_FAULT))
        mode = np.where(transit, np.where(self.opening, M.MODE_OPENING, M.MODE_CLOSING), mode)
        mode = np.where(faulted & ~transit, M.MODE_FAULT, mode)
        if not self.enabled:
            mode = np.where(~transit & ~faulted, M.MODE_DISABLED, mode)
        return dict(step=s['step'], time=s['time'], reference_lift=s['reference_lift'],
                    feedback_lift=s['feedback_lift'], error_lift=s['reference_lift'] - s['feedback_lift'],
                    reference_velocity=r * s['reference_velocity'], feedback_velocity=r * s['feedback_velocity'],
                    reference_current=s['reference_current'], feedback_current=s['feedback_current'],
                    output_voltage=s['output_voltage'], mode=mode.astype(np.uint8))

    def _onehot(self, i):
        m = np.zeros(self.n, dtype=bool)
        m[i] = True
        return m

    # -- reporting -------------------------------------------------------------------
    def positions(self) -> list[str]:
        """Per valve: 'closed', 'open', 'opening', 'closing' or 'stranded' (de-energised in between)."""
        out = []
        seated, at_stop = self._last_seated, self._last_at_stop
        for i in range(self.n):
            if self.phase[i] != IDLE:
                out.append('opening' if self.opening[i] else 'closing')
            elif seated is None:
                out.append('unknown')
            else:
                out.append('closed' if seated[i] else 'open' if at_stop[i] else 'stranded')
        return out

    def health(self) -> tuple[str, str]:
        """('OK' | 'WARN' | 'ERROR', message): faults, else whether openings are held for want of plans."""
        sup = self.supervisor
        if sup.faulted().any():
            return 'ERROR', f'faults: {sup.summary()}'
        rpm = self._engine.speed_rpm if self._engine else 0.0
        if self.counters['no_covering_plan_steps'] and not any(self.store.can_open(k, rpm) for k in set(self.kinds)):
            return 'WARN', 'no covering plan: valves held closed'
        return 'OK', 'OK'

    def status(self) -> dict:
        sup = self.supervisor
        pos = self.positions()
        return dict(faults=sup.summary(),
                    per_valve={self.names[i]: {'faults': fault_names(int(sup.faults[i]) | sup.global_faults),
                                               'position': pos[i]}
                               for i in range(self.n) if sup.faults[i] or sup.global_faults},
                    counters=dict(self.counters), enabled=self.enabled,
                    plans={f'{k}/{d}': [pl.engine_speed_rpm for pl in self.store.plans(k, d)]
                           for k in ('intake', 'exhaust') for d in ('open', 'close')})
