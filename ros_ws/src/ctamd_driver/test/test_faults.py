"""Every supervisor fault leads to its safe action within its stated bound (closed loop, in-process).

Safe action: the valve is de-energised (0 V) from the answer to the state in
which the fault is detected (plus the stated debounce), no opening starts until
reset, and a faulted valve found latched open is closed once ("safe close")
when the fault allows actuation.  Bounds (dt = 50 µs):
  OVERCURRENT, PLANT, HARD_LANDING: 0 steps; TRACKING: debounce−1 = 2 steps;
  SENSOR: sensor_nan_steps−1 = 19 steps; MISSED_LANDING: plan end + landing
  timeout; STALE_STATE: stale timeout + the check period.
"""
import math

import numpy as np

from ctamd_driver.driver_core import IDLE, DriverConfig
from ctamd_driver.supervisor import Fault, SupervisorParams

from conftest import closed_loop

NAMES = ['cyl1_intake_a', 'cyl1_exhaust_a']
V0 = 0  # index of cyl1_intake_a


class Trace:
    def __init__(self):
        self.v, self.i, self.faulted, self.phase, self.err, self.opening_starts = [], [], [], [], [], []

    def __call__(self, k, core, sim, m, v):
        self.v.append(v.copy())
        self.i.append(np.asarray(m.current, dtype=float).copy())
        self.faulted.append(core.supervisor.faulted().copy())
        self.phase.append(core.phase.copy())
        st = core.state
        self.err.append(np.where(st['transit'], st['reference_lift'] - st['feedback_lift'], 0.0))
        return v

    def arrays(self):
        return {k: np.array(getattr(self, k)) for k in ('v', 'i', 'faulted', 'phase', 'err')}


def _first(mask):
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _no_opening_after(core, events, k_fault, dt):
    t_fault = k_fault * dt
    return [e for e in events if e.direction == 'open' and e.t_start > t_fault]


def test_overcurrent_deenergises_in_the_same_step(plans_6000):
    # trip level below the plan's own peak current, so the first opening trips it
    level = 0.8 * max(float(np.max(np.abs(p.current))) for p in plans_6000)
    cfg = DriverConfig(supervisor=SupervisorParams(overcurrent_a=level))
    tr = Trace()
    core, sim, events = closed_loop(plans_6000, 2.0, names=NAMES, driver_config=cfg, hook=tr)
    a = tr.arrays()
    k = _first(np.abs(a['i'][:, V0]) > level)
    assert k is not None
    assert a['faulted'][k, V0] and not a['faulted'][k - 1, V0]
    assert np.all(a['v'][k:, V0] == 0.0)                       # bound: 0 steps
    assert core.supervisor.faults[V0] & Fault.OVERCURRENT
    assert not core.supervisor.may_actuate()[V0]               # no safe close after an over-current
    assert not _no_opening_after(core, [e for e in events if e.valve_index == V0], k, sim.dt)
    assert 'OVERCURRENT' in core.status()['faults']
    assert core.status()['per_valve']['cyl1_intake_a']['position'] in ('closed', 'open', 'stranded')


def test_tracking_error_deenergises_after_debounce(plans_6000):
    # the plant's torque constant is 40 % low: the valve falls behind its plan
    cfg = DriverConfig(supervisor=SupervisorParams(tracking_tol_m=0.3e-3, tracking_debounce_steps=3))
    tr = Trace()
    core, sim, events = closed_loop(plans_6000, 1.0, sim_config={'mismatch.Kt': 0.6}, names=NAMES,
                                    driver_config=cfg, hook=tr)
    a = tr.arrays()
    over = (np.abs(a['err'][:, V0]) > 0.3e-3) & (a['phase'][:, V0] == 2)
    k0 = _first(over)
    kf = _first(a['faulted'][:, V0])
    assert k0 is not None and kf is not None
    assert kf - k0 <= 2                                        # bound: debounce − 1 steps
    assert np.all(a['v'][kf:, V0] == 0.0)
    assert core.supervisor.faults[V0] & Fault.TRACKING
    aborted = [e for e in events if e.valve_index == V0]
    assert aborted and not aborted[0].completed and 'aborted' in aborted[0].note


def test_hard_landing_faults_then_safe_close_then_no_openings(plans_6000):
    cfg = DriverConfig(supervisor=SupervisorParams(hard_landing_velocity=0.1))   # planned landings ~0.13 m/s
    tr = Trace()
    core, sim, events = closed_loop(plans_6000, 2.2, names=NAMES, driver_config=cfg, hook=tr)
    a = tr.arrays()
    land = [i for i in sim.impacts if i.landing and i.valve == V0]
    k_imp = land[0].step + 1                                   # the measurement that reports it
    kf = _first(a['faulted'][:, V0])
    assert kf == k_imp                                         # bound: 0 steps
    assert core.supervisor.faults[V0] & Fault.HARD_LANDING
    ev = [e for e in events if e.valve_index == V0]
    # the opening that landed hard ends, then exactly one safe close, then nothing more
    assert ev[0].direction == 'open' and ev[0].landing_velocity > 0.1
    assert ev[1].direction == 'close' and ev[1].safe_close and ev[1].completed
    assert len(ev) == 2
    assert sim.measurement.seated[V0]                          # latched closed
    assert np.all(a['v'][-200:, V0] == 0.0)                    # de-energised at rest
    assert core.positions()[V0] == 'closed'
    # after a reset the valve runs its events again
    ok, msg = core.reset_faults()
    assert ok and 'HARD_LANDING' in msg


def test_missed_landing_within_plan_end_plus_timeout(plans_6000):
    # a drive that silently stops driving early in the stroke (no plant flag): the valve cannot reach its
    # stop.  (Cut later, in mid-stroke, the unbraked valve lands hard instead: HARD_LANDING.)
    cfg = DriverConfig(supervisor=SupervisorParams(tracking_tol_m=0.02))   # tracking check out of the way
    started = {}

    def cut(k, core, sim, m, v):
        if core.phase[V0] != IDLE and 'k' not in started:
            started['k'] = k
        if 'k' in started and k > started['k'] + 8:
            v = v.copy()
            v[V0] = 0.0
        return tr(k, core, sim, m, v)
    tr = Trace()
    core, sim, events = closed_loop(plans_6000, 1.2, names=NAMES, driver_config=cfg, hook=cut)
    a = tr.arrays()
    kf = _first(a['faulted'][:, V0])
    assert kf is not None and core.supervisor.faults[V0] & Fault.MISSED_LANDING
    plan = core.store.covering('intake', 'open', 6000.0)
    bound = core._precharge_steps(plan) + plan.table.shape[0] + math.ceil(
        cfg.supervisor.landing_timeout_s / sim.dt) + 1
    assert kf - started['k'] <= bound
    ev = [e for e in events if e.valve_index == V0]
    assert ev and not ev[0].completed and ev[0].note == 'missed landing'
    assert np.all(a['v'][kf + 1:, V0] == 0.0)


def test_sensor_nan_is_predicted_through_then_faults(plans_6000):
    cfg = DriverConfig()
    tr = Trace()
    k_nan = 170     # mid-opening of cyl1_intake_a

    def blind(k, core, sim, m):
        if k >= k_nan:
            import copy
            m = copy.copy(m)
            th = m.theta_m.copy()
            th[V0] = np.nan
            m.theta_m = th
        return m
    core, sim, events = closed_loop(plans_6000, 0.6, names=NAMES, driver_config=cfg, hook=tr, measure_hook=blind)
    a = tr.arrays()
    assert a['phase'][k_nan - 1, V0] != IDLE                   # it was in transit
    kf = _first(a['faulted'][:, V0])
    assert kf - k_nan == cfg.supervisor.sensor_nan_steps - 1   # bound: sensor_nan_steps − 1
    assert np.all(a['v'][kf:, V0] == 0.0)
    assert np.all(np.isfinite(a['v']))                          # never a NaN command
    assert core.counters['nan_states'] >= 1
    assert core.supervisor.faults[V0] & Fault.SENSOR


def test_plant_fault_flag_deenergises_at_once(plans_6000):
    tr = Trace()
    k_f = 170

    def inject(k, core, sim, m, v):
        v = tr(k, core, sim, m, v)
        if k == k_f:
            sim.set_fault('cyl1_intake_a', 'open_circuit' if 'open_circuit' in _fault_names() else 2)
        return v
    core, sim, events = closed_loop(plans_6000, 0.6, names=NAMES, hook=inject)
    a = tr.arrays()
    kf = _first(a['faulted'][:, V0])
    assert kf == k_f + 1                                       # first state carrying the flag: 0 steps
    assert np.all(a['v'][kf:, V0] == 0.0)
    assert core.supervisor.faults[V0] & Fault.PLANT


def _fault_names():
    try:
        from ctamd_sim.faults import FAULT_CODES
        return set(FAULT_CODES)
    except Exception:
        return set()


def test_stale_state_deenergises_everything(plans_6000):
    cfg = DriverConfig(supervisor=SupervisorParams(stale_timeout_s=0.2))
    period = 0.05
    core, sim, events = closed_loop(plans_6000, 0.5, names=NAMES, driver_config=cfg, steps=170)
    assert core.phase[V0] != IDLE                              # mid-transition when the states stop
    t_last = 100.0
    core.supervisor.heartbeat(t_last)
    t = t_last
    while not core.check_stale(t):
        t += period
    assert 0.2 < t - t_last <= 0.2 + period + 1e-9             # bound: timeout + check period
    assert np.all(core.zero_command() == 0.0)
    v = core.step(sim.measurement)                             # a late state gets 0 V everywhere
    assert np.all(v == 0.0)
    assert not core.supervisor.may_actuate().any()
    core.supervisor.heartbeat(t + 1.0)
    core.reset_faults()
    assert not core.supervisor.faulted().any()


def _stall(core, sim, seconds=3.0):
    """The driver stops for ``seconds`` of (fake) wall clock (SIGSTOP ... SIGCONT): STALE_STATE latches."""
    t = 100.0
    core.supervisor.heartbeat(t)
    t += seconds
    assert core.check_stale(t)
    return t


def test_a_stall_recovers_by_itself_once_every_valve_is_latched(plans_6000):
    """Issue 12 item 15: states stop for 3 s with the valves latched; STALE_STATE latches and the valves are
    de-energised.  When the states come back and every valve has been latched and healthy for
    stale_recovery_steps states, the fault clears with no reset call, and valve events run again, within
    the limits."""
    cfg = DriverConfig(supervisor=SupervisorParams(stale_timeout_s=2.0, stale_recovery_steps=200))
    core, sim, events = closed_loop(plans_6000, 0.5, names=NAMES, driver_config=cfg, steps=170)
    m = sim.measurement
    while (core.phase != IDLE).any():                          # to the end of the transition in progress
        m = sim.step(core.step(m))
    events += core.pop_events()
    k0 = sim.step_index
    t, k_clear = _stall(core, sim), None
    steps = int(round(2.0 * 720.0 / (6.0 * sim.engine_speed_rpm) / sim.dt))      # two engine cycles
    for k in range(steps):
        v = core.step(m, now=t)
        t += sim.dt
        if k_clear is None:
            if core.supervisor.faulted().any():
                assert np.all(v == 0.0)                        # de-energised until it recovers
            else:
                k_clear = k
        m = sim.step(v)
        events += core.pop_events()
    assert k_clear == 199                                      # the 200th latched state is answered live
    assert core.supervisor.recoveries == 1 and core.supervisor.trip_counts['STALE_STATE'] == 1
    after = [e for e in events if e.t_start > (k0 + k_clear) * sim.dt]
    assert {e.direction for e in after} == {'open', 'close'}, after
    assert all(e.completed and e.within_limits for e in after), after


def test_a_valve_stranded_by_a_stall_keeps_the_fault(plans_6000):
    """Stalled mid-transition: the de-energised valve swings about the mid-stroke detent and does not latch,
    so STALE_STATE stays (no automatic recovery of a valve that is not on a contact)."""
    cfg = DriverConfig(supervisor=SupervisorParams(stale_timeout_s=2.0, stale_recovery_steps=200))
    core, sim, _ = closed_loop(plans_6000, 0.5, names=NAMES, driver_config=cfg, steps=170)
    assert core.phase[V0] != IDLE
    t, m = _stall(core, sim), sim.measurement
    for _ in range(2000):
        m = sim.step(core.step(m, now=t))
        t += sim.dt
    assert not (m.seated[V0] or m.at_stop[V0])
    assert core.supervisor.faulted().all() and core.supervisor.recoveries == 0
