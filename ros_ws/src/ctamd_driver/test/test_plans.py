"""Plan validation, the per-speed store and its covering rule, the re-plan policy."""

import numpy as np
import pytest

from ctamd_model import DriveParams, SuiteParams
from ctamd_driver.plans import PlanError, PlanSample, PlanStore, ReplanPolicy, validate_plan

from conftest import quintic_plan


def test_valid_plan_passes_and_gets_metrics(actuator, drive, limits):
    p = validate_plan(quintic_plan(), actuator, drive, limits)
    assert p.t_5_95 == pytest.approx(0.6215 * 4.5e-3, rel=0.01)
    assert p.landing_velocity < 1e-9
    assert p.ohmic_loss > 0


@pytest.mark.parametrize('mutate, match', [
    (lambda p: setattr(p, 'time', p.time[::-1].copy()), 'time'),
    (lambda p: p.time.__setitem__(5, p.time[4]), 'strictly increasing'),
    (lambda p: setattr(p, 'current', p.current[:-1]), 'samples'),
    (lambda p: p.voltage.__setitem__(3, np.nan), 'NaN'),
    (lambda p: p.omega_m.__setitem__(3, np.inf), 'NaN or inf'),
    (lambda p: setattr(p, 'current', p.current * 20), 'peak current'),
    (lambda p: setattr(p, 'voltage', p.voltage * 10), 'peak voltage'),
    (lambda p: setattr(p, 'valve_kind', 'exhust'), 'kind'),
    (lambda p: setattr(p, 'direction', 'up'), 'direction'),
    (lambda p: setattr(p, 'engine_speed_rpm', float('nan')), 'engine_speed'),
    (lambda p: setattr(p, 'engine_speed_rpm', -5.0), 'engine_speed'),
    (lambda p: setattr(p, 'lift', p.lift + 1e-3), 'inconsistent'),
    (lambda p: setattr(p, 'params_digest', 'abc'), 'digest'),
])
def test_bad_plans_are_rejected_with_a_reason(actuator, drive, limits, mutate, match):
    p = quintic_plan()
    mutate(p)
    with pytest.raises(PlanError, match=match):
        validate_plan(p, actuator, drive, limits, digest=SuiteParams().digest())


# issue 12 item 14: a plan's current must produce its motion, and its digest is required
def test_a_plan_whose_current_does_not_move_it_is_rejected(actuator, drive, limits):
    p = quintic_plan(current=np.zeros(91))
    with pytest.raises(PlanError, match='current disagrees with the motion'):
        validate_plan(p, actuator, drive, limits)
    with pytest.raises(PlanError, match='current disagrees'):
        validate_plan(quintic_plan(current=quintic_plan().current * 1.2), actuator, drive, limits)
    validate_plan(quintic_plan(current=quintic_plan().current * 1.01), actuator, drive, limits)   # within 5 % Kc


def test_a_known_external_torque_explains_a_plan_that_counts_on_it(actuator, drive, limits):
    gas = 1.0     # N·m the plan is planned against (an exhaust opening's gas force)
    p = quintic_plan('exhaust', current=quintic_plan().current + gas / actuator.Kt)
    with pytest.raises(PlanError, match='disagrees'):
        validate_plan(p, actuator, drive, limits)
    validate_plan(quintic_plan('exhaust', current=p.current), actuator, drive, limits, external_torque=1.0)


def test_a_plan_without_a_digest_is_rejected_unless_the_check_is_off(actuator, drive, limits):
    digest = SuiteParams().digest()
    with pytest.raises(PlanError, match=r'digest \(none\) differs'):
        validate_plan(quintic_plan(params_digest=''), actuator, drive, limits, digest=digest)
    validate_plan(quintic_plan(params_digest=''), actuator, drive, limits, digest='')
    validate_plan(quintic_plan(), actuator, drive, limits, digest=digest)


def test_the_driver_refuses_a_zero_current_plan_without_a_digest():
    """What the attack sent: zero current, empty digest, through the DriverCore (digest required by default)."""
    from ctamd_driver.driver_core import DriverConfig, DriverCore
    real = quintic_plan()
    for plan in (quintic_plan(current=np.zeros(real.time.size), params_digest=''),
                 quintic_plan(current=np.zeros(real.time.size)), quintic_plan(params_digest='')):
        core = DriverCore(['cyl1_intake_a'])
        with pytest.raises(PlanError):
            core.add_plan(plan)
        assert core.counters['rejected_plans'] == 1 and not core.store.plans('intake', 'open')
    assert DriverCore(['cyl1_intake_a'], config=DriverConfig(require_digest_match=False)).add_plan(
        quintic_plan(params_digest=''))


def test_limit_checks(actuator, drive, limits):
    with pytest.raises(PlanError, match='5-95'):
        validate_plan(quintic_plan(T=6e-3), actuator, drive, limits)     # 4.2 ms > 3.5 ms
    validate_plan(quintic_plan(T=6e-3, rpm=4000.0), actuator, drive, limits)  # 5.25 ms allowed
    p = quintic_plan()
    p.omega_m[-1] = 0.5 / actuator.r
    with pytest.raises(PlanError, match='landing'):
        validate_plan(p, actuator, drive, limits)
    p = quintic_plan()
    for c in ('time', 'theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage'):
        setattr(p, c, getattr(p, c)[:60])          # stops short of the stop
    with pytest.raises(PlanError, match='must end'):
        validate_plan(p, actuator, drive, limits)
    p = quintic_plan()
    p.direction = 'close'                          # an opening labelled as a closing
    with pytest.raises(PlanError, match='must start'):
        validate_plan(p, actuator, drive, limits)
    one_sign = DriveParams(topology='single_switch')
    p = quintic_plan()
    assert p.current.min() < -1.0 and p.current.max() > 1.0   # the model's current for it has both signs
    with pytest.raises(PlanError, match='one current sign'):
        validate_plan(p, actuator, one_sign, limits)
    validate_plan(p, actuator, drive, limits)   # the H-bridge carries both signs


def test_store_covering_rule_and_close_fallback(actuator, drive, limits):
    s = PlanStore(actuator, drive, limits, dt=50e-6)
    assert not s.can_open('intake', 1500)
    assert s.for_close('intake', 1500) == (None, False)
    for rpm in (3000.0, 6000.0):
        s.add(quintic_plan('intake', 'open', rpm))
        s.add(quintic_plan('intake', 'close', rpm))
    s.add(quintic_plan('exhaust', 'open', 6000.0))
    assert s.covering('intake', 'open', 2000).engine_speed_rpm == 3000.0
    assert s.covering('intake', 'open', 3000).engine_speed_rpm == 3000.0
    assert s.covering('intake', 'open', 3001).engine_speed_rpm == 6000.0
    assert s.covering('intake', 'open', 6500) is None
    assert s.can_open('intake', 5000) and not s.can_open('intake', 6500)
    assert not s.can_open('exhaust', 1000)          # no close plan for exhaust: never open
    plan, cov = s.for_close('intake', 6500)
    assert plan.engine_speed_rpm == 6000.0 and not cov   # closing takes the fastest one
    with pytest.raises(PlanError):
        s.add(quintic_plan('intake', 'open', 7000.0, T=20e-3))
    assert s.rejected == 1 and s.max_speed('intake', 'open') == 6000.0


def test_store_resamples_and_computes_leads(actuator, drive, limits):
    s = PlanStore(actuator, drive, limits, dt=25e-6)
    p = s.add(quintic_plan(dt=50e-6))
    assert p.table.shape[1] == 6 and p.table.shape[0] == 181
    assert p.lead_open == pytest.approx(2.25e-3, abs=1e-6)   # quintic is symmetric: half-lift at T/2
    q = s.add(quintic_plan(direction='close'))
    assert q.lead_close == pytest.approx(2.25e-3, abs=1e-6)


def test_plan_sample_has_named_fields_and_holds_the_ends(actuator, drive, limits):
    dt = 50e-6
    st = PlanStore(actuator, drive, limits, dt)
    p = st.add(quintic_plan(T=4.5e-3, dt=20e-6))       # planned at 20 µs, resampled at 50 µs
    n = p.n_samples
    assert n == 91
    s = p.sample(10)
    assert isinstance(s, PlanSample) and s.time == pytest.approx(10 * dt)
    for c in ('theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage'):
        assert getattr(s, c) == pytest.approx(np.interp(10 * dt, p.time, getattr(p, c)), abs=1e-12)
        assert p.column(c)[10] == getattr(s, c)
    assert p.sample(-3) == p.sample(0) and p.sample(0).lift == pytest.approx(0.0, abs=1e-12)
    assert p.sample(n + 7) == p.sample(n - 1) and p.sample(n - 1).lift == pytest.approx(actuator.full_lift)


def test_store_keeps_fastest_when_full(actuator, drive, limits):
    s = PlanStore(actuator, drive, limits, dt=50e-6, max_per_key=3)
    for rpm in (6000, 1000, 2000, 3000, 4000):
        s.add(quintic_plan(rpm=float(rpm)))
    speeds = [p.engine_speed_rpm for p in s.plans('intake', 'open')]
    assert speeds == [3000.0, 4000.0, 6000.0]


def test_replan_policy_asks_for_a_plan_covering_the_speed_within_the_deadband(actuator, drive, limits):
    """The default deadband: 0.05 % of the speed (>= 2 rpm), asked for at speed + half of it."""
    s = PlanStore(actuator, drive, limits, dt=50e-6)
    pol = ReplanPolicy(s, prefetch_rpm=(), kinds=('intake',))
    assert pol.deadband(5000.0) == pytest.approx(2.5) and pol.deadband(1000.0) == 2.0
    pol.set_target(5000.0)
    reqs = pol.due(0.0)
    assert sorted(reqs) == [('intake', 'close', 5001.25), ('intake', 'open', 5001.25)]
    for d in ('open', 'close'):
        s.add(quintic_plan('intake', d, 5001.25))
        pol.answered('intake', d, 5001.25, True, 0.1)
    for rpm in (4998.8, 5000.0, 5001.25):         # ± deadband/2 around the target: the same plan serves
        pol.set_target(rpm)
        assert pol.due(1.0) == [], rpm
        assert s.covering('intake', 'open', rpm).engine_speed_rpm == 5001.25
    pol.set_target(5001.5)                          # the plan no longer covers the speed
    assert len(pol.due(2.0)) == 2
    pol.inflight.clear()
    pol.set_target(4990.0)                          # covered, but more than the deadband below the plan
    assert len(pol.due(3.0)) == 2


def test_replan_policy_deadband_inflight_backoff(actuator, drive, limits):
    s = PlanStore(actuator, drive, limits, dt=50e-6)
    pol = ReplanPolicy(s, deadband_rpm=50, deadband_frac=0.02, request_timeout=2.0, retry_min=1.0,
                       prefetch_rpm=(6000.0,), kinds=('intake',))
    reqs = pol.due(0.0)
    assert sorted(reqs) == [('intake', 'close', 6000.0), ('intake', 'open', 6000.0)]
    assert pol.due(0.1) == []                          # in flight: no duplicates
    for d in ('open', 'close'):
        s.add(quintic_plan('intake', d, 6000.0))
        pol.answered('intake', d, 6000.0, True, 0.2)
    pol.set_target(1500.0)        # asked for at speed + deadband/2 (50 rpm)
    assert sorted(pol.due(0.3)) == [('intake', 'close', 1525.0), ('intake', 'open', 1525.0)]
    pol.answered('intake', 'open', 1525.0, False, 0.4)    # planner error → backoff 1 s
    assert pol.due(0.5) == []
    assert pol.due(1.5) == [('intake', 'open', 1525.0)]
    # timeout counts as failure: the close request from t=0.3 expires at 2.3
    assert pol.due(2.4) == []
    assert pol.failures == 2
    for d in ('open', 'close'):
        s.add(quintic_plan('intake', d, 1525.0, T=8e-3))
        pol.answered('intake', d, 1525.0, True, 3.0)
    pol.inflight.clear()
    pol.set_target(1480.0)        # the 1525 plan covers it and is within the deadband (50 rpm): no request
    assert pol.due(10.0) == []
    pol.set_target(1530.0)        # above the plan: it does not cover the speed, ask at speed + deadband/2
    assert sorted(pol.due(10.0)) == [('intake', 'close', 1555.0), ('intake', 'open', 1555.0)]
    pol.inflight.clear()
    pol.set_target(1400.0)        # covered by 1525, but 125 rpm above: a plan closer to the speed
    assert len(pol.due(10.0)) == 2
    # planner unavailable: nothing is sent
    pol.inflight.clear()
    pol.set_target(2500.0)
    assert pol.due(11.0, available=False) == []
