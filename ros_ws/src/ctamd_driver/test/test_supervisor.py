"""Supervisor: each fault trips within its stated bound; reset clears."""
import numpy as np
import pytest

from ctamd_driver.supervisor import NO_ACTUATION, Fault, Supervisor, SupervisorParams, fault_names


def _step(sup, n=4, current=0.0, transit=False, err=0.0, ok=True, plant=0):
    f = lambda v, dt=float: np.full(n, v, dtype=dt)  # noqa: E731
    return sup.check_step(f(current), f(transit, bool), f(err), f(ok, bool), f(plant, int))


def test_overcurrent_trips_in_the_same_step():
    sup = Supervisor(4, SupervisorParams(overcurrent_a=50.0))
    assert not _step(sup, current=49.0)
    new = sup.check_step(np.array([0, 51.0, -60.0, 0]), np.zeros(4, bool), np.zeros(4), np.ones(4, bool),
                         np.zeros(4, int))
    assert new and (sup.faults != 0).tolist() == [False, True, True, False]
    assert (sup.faults[1] & Fault.OVERCURRENT) and not sup.may_actuate()[1] and sup.may_actuate()[0]


def test_tracking_error_trips_after_debounce_only_in_transit():
    p = SupervisorParams(tracking_tol_m=1e-3, tracking_debounce_steps=3)
    sup = Supervisor(4, p)
    for _ in range(10):
        assert not _step(sup, transit=False, err=5e-3)     # latched valves are not tracked
    assert not _step(sup, transit=True, err=2e-3)
    assert not _step(sup, transit=True, err=2e-3)
    assert _step(sup, transit=True, err=2e-3)             # 3rd consecutive sample → bound 2 steps
    assert sup.faulted().all()
    assert sup.may_actuate().all()                              # a safe close is still allowed
    sup.reset()
    assert not sup.faulted().any()
    _step(sup, transit=True, err=2e-3); _step(sup, transit=True, err=0.0)   # noqa: E702
    assert not _step(sup, transit=True, err=2e-3)          # the count restarts


def test_sensor_nan_and_plant_fault():
    sup = Supervisor(2, SupervisorParams(sensor_nan_steps=5))
    for k in range(4):
        assert not _step(sup, n=2, ok=False, current=np.nan)
    assert _step(sup, n=2, ok=False, current=np.nan)
    assert sup.faulted().all()
    assert sup.faults[0] & Fault.SENSOR
    sup2 = Supervisor(2)
    new = sup2.check_step(np.zeros(2), np.zeros(2, bool), np.zeros(2), np.ones(2, bool), np.array([0, 2]))
    assert new and sup2.faulted().tolist() == [False, True] and not sup2.may_actuate()[1]


def test_landing_faults():
    sup = Supervisor(3, SupervisorParams(hard_landing_velocity=0.6))
    assert sup.report_landing(np.array([True, True, False]), np.array([0.2, 0.7, 2.0])).tolist() == \
        [False, True, False]
    assert sup.report_missed_landing(np.array([False, False, True])).tolist() == [False, False, True]
    assert fault_names(sup.faults[1]) == ['HARD_LANDING'] and fault_names(sup.faults[2]) == ['MISSED_LANDING']
    assert sup.summary() == 'HARD_LANDING, MISSED_LANDING'
    ok, msg = sup.reset()
    assert ok and 'HARD_LANDING' in msg and sup.summary() == 'OK'


def test_stale_state_within_timeout_plus_check_period():
    sup = Supervisor(2, SupervisorParams(stale_timeout_s=0.5))
    assert not sup.check_stale(100.0)        # never had a state: nothing to be stale
    sup.heartbeat(100.0)
    period = 0.1
    t = 100.0
    while not sup.check_stale(t):
        t += period
    assert 0.5 < t - 100.0 <= 0.5 + period + 1e-9
    assert sup.faulted().all() and not sup.may_actuate().any()
    assert Fault.STALE_STATE & NO_ACTUATION
    sup.heartbeat(t)
    sup.reset()
    assert not sup.faulted().any()


def test_params_validation():
    with pytest.raises(ValueError):
        SupervisorParams(overcurrent_a=-1)
    with pytest.raises(ValueError):
        SupervisorParams(sensor_nan_steps=0)


# issue 12 item 15: STALE_STATE (a stall, not a danger) clears by itself once the valves are latched again
def test_stale_state_recovers_after_enough_latched_healthy_states():
    sup = Supervisor(2, SupervisorParams(stale_timeout_s=0.5, stale_recovery_steps=3))
    sup.heartbeat(100.0)
    assert sup.check_stale(103.0)                       # stopped for 3 s
    latched, ok, none = np.ones(2, bool), np.ones(2, bool), np.zeros(2, int)
    sup.heartbeat(103.0)                                # the states are back
    assert not sup.check_recovery(np.array([True, False]), ok, none)    # one valve still off its contact
    assert not sup.check_recovery(latched, ok, none)
    assert not sup.check_recovery(latched, np.array([True, False]), none)   # a NaN sensor restarts the count
    assert [sup.check_recovery(latched, ok, none) for _ in range(3)] == [False, False, True]
    assert not sup.faulted().any() and sup.may_actuate().all()
    assert sup.recoveries == 1 and 'STALE_STATE recovered' in sup.log[-1]
    assert not sup.check_recovery(latched, ok, none)    # nothing left to recover


def test_dangerous_faults_still_need_the_manual_reset():
    sup = Supervisor(2, SupervisorParams(stale_timeout_s=0.5, stale_recovery_steps=2))
    _step(sup, n=2, current=1e3)                        # OVERCURRENT on both
    sup.heartbeat(100.0)
    assert sup.check_stale(101.0)
    latched, ok = np.ones(2, bool), np.ones(2, bool)
    for _ in range(10):
        sup.check_recovery(latched, ok, np.zeros(2, int))
    assert sup.global_faults == 0                       # the stall is over ...
    assert (sup.faults == int(Fault.OVERCURRENT)).all() and not sup.may_actuate().any()   # ... the danger is not
    assert not Supervisor(2, SupervisorParams(stale_recovery_steps=0)).check_recovery(latched, ok, np.zeros(2, int))
    sup.reset()
    assert not sup.faulted().any()


def test_stale_recovery_is_off_with_zero_steps():
    sup = Supervisor(1, SupervisorParams(stale_timeout_s=0.5, stale_recovery_steps=0))
    sup.heartbeat(0.0)
    assert sup.check_stale(1.0)
    for _ in range(1000):
        assert not sup.check_recovery(np.ones(1, bool), np.ones(1, bool), np.zeros(1, int))
    assert sup.faulted().all()
