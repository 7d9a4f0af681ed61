"""PlannerService: request validation, cache use, re-verification, diagnosis, scheduling.

Cheap settings: Nelder–Mead budget 1200 at 3000 rpm (≈ 2 s a solve); these tests
are about the service, not optimality (test_plan_6000.py is).
"""
import dataclasses
import math
import time

import numpy as np
import pytest

from ctamd_interfaces.srv import PlanTrajectory
from ctamd_model import SuiteParams, lift
from ctamd_model.metrics import t_5_95
from ctamd_planner.cache import PlanCache
from ctamd_planner.errors import Infeasible, InvalidRequest, PlannerError, SolveAborted, SolverFailed, result_code
from ctamd_planner.phase_plane import PhaseGrid, Problem
from ctamd_planner.reference import ReferenceResult
from ctamd_planner.collocation import CollocationResult
from ctamd_planner import yardstick as yardstick_mod
from ctamd_planner.scheduler import SolveScheduler
from ctamd_planner.service import PlannerService, PlanRequest, ServiceConfig
from ctamd_planner.solvers import SOLVERS, Solved, Solver, register
from ctamd_planner.solvers import runs as runs_mod
from ctamd_planner.solvers.baseline import baseline_plan
from ctamd_planner.verify import check_samples
from sim import simulate_voltage

R = PlanTrajectory.Response
INVALID_REQUEST, INFEASIBLE, SOLVER_FAILED = R.INVALID_REQUEST, R.INFEASIBLE, R.SOLVER_FAILED

BUDGET = 1200
NAN, INF = float('nan'), float('inf')


class Log(list):
    def __call__(self, msg):
        self.append(msg)


def make(cache_dir, suite=None, **cfg):
    kw = dict(max_evaluations=BUDGET, reference_time_limit=2.0)
    kw.update(cfg)
    log = Log()
    return PlannerService(suite, PlanCache(cache_dir), ServiceConfig(**kw), log=log), log


@pytest.fixture(scope='module')
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp('plans')


@pytest.fixture(scope='module')
def solved(cache_dir):
    """3000 rpm intake opening, solved once for the module (also fills the cache)."""
    svc, log = make(cache_dir)
    served = svc.plan(PlanRequest(3000.0, 'intake', 'open'))
    return svc, served


def valid_trajectory(s, prob):
    t = s['time']
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert all(s[k].shape == t.shape for k in ('theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage'))
    a = prob.suite.actuator
    opening = prob.direction == 'open'
    assert float(t_5_95(t, s['lift'], a.full_lift, opening)) <= prob.t_5_95_limit * (1 + 1e-3)
    assert np.all(s['current'] <= 0.05) or np.all(s['current'] >= -0.05)


# -- validation ------------------------------------------------------------------------
BAD = [
    (dict(engine_speed_rpm=NAN), INVALID_REQUEST, 'finite'),
    (dict(engine_speed_rpm=INF), INVALID_REQUEST, 'finite'),
    (dict(engine_speed_rpm=-INF), INVALID_REQUEST, 'finite'),
    (dict(engine_speed_rpm=0.0), INVALID_REQUEST, '> 0'),
    (dict(engine_speed_rpm=-3000.0), INVALID_REQUEST, '> 0'),
    (dict(engine_speed_rpm=25000.0), INVALID_REQUEST, 'out of range'),
    (dict(engine_speed_rpm=50.0), INVALID_REQUEST, 'out of range'),
    (dict(valve_kind='diesel'), INVALID_REQUEST, 'valve_kind'),
    (dict(valve_kind=''), INVALID_REQUEST, 'valve_kind'),
    (dict(direction='sideways'), INVALID_REQUEST, 'direction'),
    (dict(method='simplex'), INVALID_REQUEST, 'method'),
    (dict(topology='triac'), INVALID_REQUEST, 'topology'),
    (dict(sample_rate_hz=NAN), INVALID_REQUEST, 'sample_rate_hz'),
    (dict(sample_rate_hz=-20000.0), INVALID_REQUEST, 'sample_rate_hz'),
    (dict(sample_rate_hz=10.0), INVALID_REQUEST, 'sample_rate_hz'),
    (dict(bus_voltage=-24.0), INVALID_REQUEST, 'bus_voltage'),
    (dict(bus_voltage=NAN), INVALID_REQUEST, 'bus_voltage'),
    (dict(bus_voltage=1e6), INVALID_REQUEST, 'bus_voltage'),
    (dict(current_limit=-1.0), INVALID_REQUEST, 'current_limit'),
    (dict(current_limit=INF), INVALID_REQUEST, 'current_limit'),
    (dict(landing_velocity_max=-0.3), INVALID_REQUEST, 'landing_velocity_max'),
    (dict(gas_force_peak=200.0), INVALID_REQUEST, 'exhaust opening'),                  # intake
    (dict(valve_kind='exhaust', direction='close', gas_force_peak=200.0), INVALID_REQUEST, 'exhaust opening'),
    (dict(valve_kind='exhaust', gas_force_peak=-5.0), INVALID_REQUEST, 'gas_force_peak'),
    (dict(valve_kind='exhaust', gas_force_peak=200.0, gas_force_decay=-1e-3), INVALID_REQUEST, 'gas_force_decay'),
    (dict(landing_velocity_max=0.1), INFEASIBLE, 'landing_velocity'),      # below the hump crossing speed
]


@pytest.mark.parametrize('fields,code,text', BAD, ids=[f'{c}-{t}-{i}' for i, (_, c, t) in enumerate(BAD)])
def test_bad_requests_are_typed_errors(tmp_path, fields, code, text):
    svc, _ = make(tmp_path)
    kw = dict(engine_speed_rpm=3000.0, valve_kind='intake', direction='open')
    kw.update(fields)
    with pytest.raises(PlannerError) as e:
        svc.resolve(PlanRequest(**kw))
    assert e.value.code == code, str(e.value)
    assert text in str(e.value)
    if code == INVALID_REQUEST:
        assert e.value.field == list(fields)[-1]         # the offending field is the last one given
    assert svc.stats['solves'] == 0


def test_result_codes_are_the_message_constants():
    assert result_code(None) == R.SUCCESS
    assert InvalidRequest('x', 'f').code == R.INVALID_REQUEST
    assert Infeasible('bus_voltage', 'x').code == R.INFEASIBLE
    assert SolveAborted('x').code == SolverFailed('x').code == R.SOLVER_FAILED
    assert PlannerError('x').code == result_code(ValueError('x')) == R.INTERNAL_ERROR


def test_a_registered_solver_is_served_by_its_name(tmp_path):
    class Echo(Solver):           # the baseline under another name
        name = 'test_echo'

        def lookup(self, job):
            return Solved(baseline_plan(job.problem), self.name, False)

        def solve(self, job, guard):
            return self.lookup(job)

    register(Echo)
    try:
        with pytest.raises(ValueError):
            register(Echo)
        svc, _ = make(tmp_path)
        s = svc.plan(PlanRequest(6000.0, 'intake', 'open', 'test_echo'))
        assert s.solved.method == 'test_echo' and s.message.startswith('test_echo intake/open')
        assert s.metrics['ohmic_loss'] == svc.plan(PlanRequest(6000.0, 'intake', 'open', 'baseline')).metrics['ohmic_loss']
    finally:
        SOLVERS.pop('test_echo')
    with pytest.raises(InvalidRequest):
        PlanRequest(6000.0, 'intake', 'open', 'test_echo')


def test_one_sign_drive_of_the_wrong_sign_is_infeasible(tmp_path):
    suite = SuiteParams.from_dict({'drive': {'current_sign': 1}})
    svc, _ = make(tmp_path, suite)
    with pytest.raises(Infeasible) as e:
        svc.resolve(PlanRequest(3000.0, 'intake', 'open', topology='single_switch'))
    assert e.value.limit == 'current_sign'


# -- solve, cache, persistence -----------------------------------------------------------
def test_first_request_solves_second_is_cached(solved):
    svc, first = solved
    assert not first.from_cache and first.metrics['evaluations'] > 0 and first.metrics['solve_wall_time'] > 0
    valid_trajectory(first.samples, first.job.problem)
    again = svc.plan(PlanRequest(3000.0, 'intake', 'open'))
    assert again.from_cache and again.metrics['solve_wall_time'] == 0.0
    assert again.metrics['ohmic_loss'] == first.metrics['ohmic_loss']
    assert '(cached)' in again.message
    # exhaust without a gas force is the same physics: the same cached solution, labelled exhaust
    ex = svc.plan(PlanRequest(3000.0, 'exhaust', 'open'))
    assert ex.from_cache and ex.job.valve_kind == 'exhaust'
    assert ex.metrics['ohmic_loss'] == first.metrics['ohmic_loss']


def test_sample_rate_and_metrics(solved):
    svc, _ = solved
    s = svc.plan(PlanRequest(3000.0, 'intake', 'open', sample_rate_hz=10000.0))
    assert s.samples['sample_period'] == pytest.approx(1e-4)
    assert np.allclose(np.diff(s.samples['time'])[:-1], 1e-4)
    m = s.metrics
    assert m['current_sign'] == -1 and m['switches_needed'] == 1
    assert m['t_5_95'] <= m['t_5_95_limit'] and m['duration'] <= m['duration_limit']
    assert m['landing_velocity'] <= 0.3 and m['peak_current'] <= 100.0 and m['peak_voltage'] <= 24.0 * 1.02


def test_persisted_cache_answers_without_solving(solved, cache_dir):
    fresh, _ = make(cache_dir)                       # a restarted node
    job = fresh.resolve(PlanRequest(3000.0, 'intake', 'open'))
    s = fresh.lookup(job)
    assert s is not None and s.from_cache
    assert fresh.serve(job, s).metrics['ohmic_loss'] == pytest.approx(solved[1].metrics['ohmic_loss'])
    assert fresh.stats['solves'] == 0


def test_changed_yaml_is_never_served_stale(solved, cache_dir):
    svc, _ = make(cache_dir, SuiteParams.from_dict({'actuator': {'Kc': 1.3}}))
    assert svc.lookup(svc.resolve(PlanRequest(3000.0, 'intake', 'open'))) is None


def test_new_speed_warm_starts_from_nearest_neighbour(solved, cache_dir):
    svc, log = make(cache_dir)
    job = svc.resolve(PlanRequest(2800.0, 'intake', 'open'))
    assert svc.lookup(job) is None
    s = svc.serve(job, svc.solve(job))
    assert any('2800 rpm' in m and 'warm start from 3000 rpm' in m for m in log), log
    valid_trajectory(s.samples, job.problem)
    assert not s.from_cache


def test_cached_plan_violating_the_requested_speed_is_not_served(solved, cache_dir):
    svc, log = make(cache_dir)
    e3000 = svc.cache.get(solved[1].job.problem, 'nelder_mead')
    assert e3000.status == 'ok'
    # the 3000 rpm solution filed under 6000 rpm: its 13 ms transition breaks the 6.7 ms window there
    p6000 = Problem(svc.suite, 6000.0, hump_velocity=svc.cfg.hump_velocity, time_margin=svc.cfg.time_margin)
    svc.cache.put(p6000, 'nelder_mead', dataclasses.replace(e3000, rpm=6000.0))
    job = svc.resolve(PlanRequest(6000.0, 'intake', 'open'))
    assert svc.lookup(job) is None
    assert any('fails re-verification' in m for m in log)
    # a corrupted current (200 %, with twice the start current the contact holds) at its own speed is not
    # served either
    p2900 = Problem(svc.suite, 2900.0, hump_velocity=svc.cfg.hump_velocity, time_margin=svc.cfg.time_margin)
    bad = 2.0 * e3000.current
    bad[0] = 2.0 * p2900.sign * PhaseGrid(p2900).start_current_max
    svc.cache.put(p2900, 'nelder_mead', dataclasses.replace(e3000, rpm=2900.0, current=bad))
    assert svc.lookup(svc.resolve(PlanRequest(2900.0, 'intake', 'open'))) is None


def test_small_budget_entry_is_not_final_for_a_bigger_budget(solved, cache_dir):
    svc, _ = make(cache_dir)
    e = svc.cache.get(solved[1].job.problem, 'nelder_mead')
    p = Problem(svc.suite, 2700.0, hump_velocity=svc.cfg.hump_velocity, time_margin=svc.cfg.time_margin)
    svc.cache.put(p, 'nelder_mead', dataclasses.replace(e, rpm=2700.0, evaluations=300, budget=300))
    job = svc.resolve(PlanRequest(2700.0, 'intake', 'open'))
    assert svc.lookup(job) is None                   # hit its 300 budget < 1200: solve again (warm)
    small, _ = make(cache_dir, max_evaluations=300)
    assert small.lookup(small.resolve(PlanRequest(2700.0, 'intake', 'open'))) is not None


def test_low_speed_reports_the_transition_time_used(solved, cache_dir):
    svc, _ = make(cache_dir)
    s = svc.plan(PlanRequest(500.0, 'intake', 'open'))
    m = s.metrics
    assert m['t_5_95_limit'] == pytest.approx(0.042)
    assert m['t_5_95'] < 0.2 * m['t_5_95_limit']       # the free swing's ~5.8 ms, not the 42 ms allowed
    assert m['duration'] < 0.3 * m['duration_limit']
    assert 'of 42.000 ms allowed' in s.message
    valid_trajectory(s.samples, s.job.problem)


def test_closing(solved, cache_dir):
    svc, _ = make(cache_dir)
    s = svc.plan(PlanRequest(3000.0, 'intake', 'close'))
    a = svc.suite.actuator
    assert s.samples['lift'][0] == pytest.approx(a.full_lift) and s.samples['lift'][-1] == pytest.approx(0.0, abs=1e-9)
    valid_trajectory(s.samples, s.job.problem)
    assert s.metrics['ohmic_loss'] == pytest.approx(solved[1].metrics['ohmic_loss'], rel=0.05)


def test_exhaust_gas_force_is_planned_for(solved, cache_dir):
    # the shape with a post-hump brake has 17 coefficients: against a gas force 1200 evaluations
    # do not reach a feasible plan, 5000 do
    svc, log = make(cache_dir, max_evaluations=5000)
    s = svc.plan(PlanRequest(3000.0, 'exhaust', 'open', gas_force_peak=150.0))
    prob = s.job.problem
    assert prob.gas_force_peak == 150.0 and not s.from_cache
    assert any('warm start from 3000 rpm' in m for m in log)     # from the nominal family
    valid_trajectory(s.samples, prob)
    m = s.metrics
    assert m['ohmic_loss'] > solved[1].metrics['ohmic_loss']
    assert m['supply_energy'] > m['ohmic_loss']                  # the coil does the work against the gas
    # the planned voltage, forward-simulated against the gas force, opens the valve as planned
    a = prob.suite.actuator
    smp = s.samples
    sol = simulate_voltage(a, smp['time'], smp['voltage'], smp['theta_m'][0], smp['current'][0],
                           1.05 * smp['time'][-1],
                           ext=lambda t: -prob.gas_force_peak * math.exp(-t / prob.gas_force_decay) * a.r,
                           held=True)
    ts = np.linspace(0.0, sol.t[-1], 20001)
    th, om, _ = sol.sol(ts)
    x = lift(a, th)
    xp = np.interp(ts, smp['time'], smp['lift'])
    on = ts <= np.interp(0.95 * a.full_lift, smp['lift'], smp['time'])   # to 95 % lift, as test_plan_6000
    assert np.max(np.abs(x[on] - xp[on])) < 2e-4
    assert float(t_5_95(ts, x, a.full_lift)) == pytest.approx(m['t_5_95'], rel=5e-2)
    k = np.nonzero(th >= a.theta_m_stop)[0]
    assert k.size and 0.0 < a.r * om[k[0]] <= prob.suite.limits.landing_velocity_max
    # without the planned-for gas force the same voltage would overshoot: the gas is really in the plan
    free = simulate_voltage(a, smp['time'], smp['voltage'], smp['theta_m'][0], smp['current'][0],
                            smp['time'][-1], held=True)
    assert np.max(np.abs(lift(a, free.sol(ts[on])[0]) - xp[on])) > 1e-3


# -- baseline --------------------------------------------------------------------------
def test_baseline(tmp_path):
    svc, _ = make(tmp_path)
    s = svc.plan(PlanRequest(6000.0, 'intake', 'open', 'baseline'))
    m = s.metrics
    assert m['current_sign'] == 2 and m['switches_needed'] == 4 and m['evaluations'] == 0
    assert m['t_5_95'] == pytest.approx(3.5e-3, rel=1e-6)
    assert svc.stats['solves'] == 0
    with pytest.raises(Infeasible) as e:
        svc.plan(PlanRequest(6000.0, 'intake', 'open', 'baseline', topology='single_switch'))
    assert e.value.limit == 'current_sign'
    with pytest.raises(Infeasible) as e:
        svc.plan(PlanRequest(6000.0, 'intake', 'open', 'baseline', bus_voltage=5.0))
    assert e.value.limit == 'bus_voltage'


# -- infeasible requests ---------------------------------------------------------------
def test_bus_voltage_too_low_for_the_speed(solved, cache_dir):
    svc, log = make(cache_dir)
    req = PlanRequest(3000.0, 'intake', 'open', bus_voltage=2.0)
    with pytest.raises(Infeasible) as e:
        svc.plan(req)
    assert e.value.code == INFEASIBLE and e.value.limit == 'bus_voltage'
    assert 'bus_voltage 2.0 is too low for 3000 rpm' in str(e.value)
    t0 = time.perf_counter()
    with pytest.raises(Infeasible) as e2:            # known now: answered from the cache
        svc.lookup(svc.resolve(req))
    assert e2.value.limit == 'bus_voltage' and time.perf_counter() - t0 < 1.0


def test_above_the_feasible_speed_range(solved, cache_dir):
    svc, _ = make(cache_dir)
    with pytest.raises(Infeasible) as e:
        svc.plan(PlanRequest(15000.0, 'intake', 'open'))
    assert e.value.limit in ('total_time', 't_5_95'), str(e.value)
    assert 'at 15000 rpm' in str(e.value)
    # faster still: the limits only tighten, so it is known at once
    with pytest.raises(Infeasible) as e2:
        svc.lookup(svc.resolve(PlanRequest(18000.0, 'intake', 'open')))
    assert e2.value.limit == e.value.limit and 'already infeasible at 15000 rpm' in str(e2.value)


def test_nelder_mead_miss_falls_back_to_the_reference(solved, cache_dir, monkeypatch):
    svc0, first = solved
    good = svc0.cache.get(first.job.problem, 'nelder_mead')
    real_nm = runs_mod.nelder_mead

    def weak_nm(grid, x0=None, max_evaluations=0, **kw):
        r = real_nm(grid, x0=None, max_evaluations=1)
        r.profile.violations['t_5_95'] = 0.5                          # never feasible
        return r

    def fake_reference(grid, starts=(), **kw):
        prof = grid.evaluate(good.current)
        return ReferenceResult(good.current, prof, 42, 0.1, True, 'fake')

    monkeypatch.setattr(runs_mod, 'nelder_mead', weak_nm)
    monkeypatch.setattr(runs_mod, 'reference_optimum', fake_reference)
    for fallback, expect in ((True, 'reference'), (False, None)):
        svc, _ = make(None, fallback_to_reference=fallback)      # memory-only cache
        req = PlanRequest(3000.0, 'intake', 'open')
        if expect:
            s = svc.plan(req)
            assert s.solved.method == 'reference' and 'fallback' in s.message
            valid_trajectory(s.samples, s.job.problem)
            assert svc.lookup(svc.resolve(req)).method == 'reference'       # and cached that way
        else:
            with pytest.raises(SolverFailed) as e:
                svc.plan(req)
            assert e.value.code == SOLVER_FAILED and 'reference optimum is feasible' in str(e.value)


# -- scheduling and cancellation -------------------------------------------------------
def test_concurrent_requests_share_one_solve(solved, cache_dir):
    svc, _ = make(cache_dir)
    sched = SolveScheduler(svc, workers=2)
    try:
        job = svc.resolve(PlanRequest(3400.0, 'intake', 'open'))
        job_ex = svc.resolve(PlanRequest(3400.0, 'exhaust', 'open', sample_rate_hz=40000.0))
        f1, shared1 = sched.submit(job)
        f2, shared2 = sched.submit(job_ex)          # same problem, other label and rate
        assert f1 is f2 and (shared1, shared2) == (False, True)
        a, b = svc.serve(job, f1.result(60)), svc.serve(job_ex, f2.result(60))
        assert svc.stats['solves'] == 1
        assert a.metrics['ohmic_loss'] == b.metrics['ohmic_loss']
        assert b.samples['time'].size > a.samples['time'].size
        assert sched.in_flight() == 0
    finally:
        sched.shutdown()


def test_shutdown_stops_a_running_solve(tmp_path):
    svc, _ = make(tmp_path, max_evaluations=10 ** 6)
    sched = SolveScheduler(svc, workers=1)
    job = svc.resolve(PlanRequest(6000.0, 'intake', 'open'))
    queued = svc.resolve(PlanRequest(5000.0, 'intake', 'open'))
    f, _ = sched.submit(job)
    fq, _ = sched.submit(queued)
    time.sleep(0.5)
    t0 = time.perf_counter()
    sched.shutdown()
    with pytest.raises(SolveAborted):
        f.result(10)
    assert time.perf_counter() - t0 < 5.0
    assert fq.cancelled()
    with pytest.raises(SolveAborted):
        sched.submit(job)


def test_solve_time_limit(tmp_path):
    svc, _ = make(tmp_path, max_evaluations=10 ** 6, solve_time_limit=0.5)
    t0 = time.perf_counter()
    with pytest.raises(SolverFailed) as e:
        svc.plan(PlanRequest(6000.0, 'intake', 'open'))
    assert 'time limit' in str(e.value) and time.perf_counter() - t0 < 5.0


def test_final_check_rejects_bad_samples(solved):
    svc, s = solved
    prob = s.job.problem
    check_samples(prob, s.samples, 'nelder_mead')
    for k, f in (('time', lambda a: a[::-1].copy()), ('voltage', lambda a: a * 10.0),
                 ('current', lambda a: -a), ('omega_m', lambda a: a * 50.0), ('lift', lambda a: a[:-1])):
        bad = dict(s.samples)
        bad[k] = f(bad[k])
        with pytest.raises(SolverFailed):
            check_samples(prob.replace(suite=dataclasses.replace(
                prob.suite, drive=dataclasses.replace(prob.suite.drive, topology='single_switch'))), bad, 'x')


def test_reference_miss_on_a_feasible_problem_is_solver_failed(solved, monkeypatch):
    svc0, first = solved
    good = svc0.cache.get(first.job.problem, 'nelder_mead')

    def failing_reference(grid, starts=(), **kw):
        prof = grid.evaluate(0.5 * good.current)            # crosses the hump too slowly: infeasible
        return ReferenceResult(0.5 * good.current, prof, 7, 0.1, False, 'Iteration limit reached')

    monkeypatch.setattr(runs_mod, 'reference_optimum', failing_reference)
    svc, _ = make(None)
    svc.cache.put(first.job.problem, 'nelder_mead', good)   # Nelder–Mead has a feasible plan here
    req = PlanRequest(3000.0, 'intake', 'open', 'reference')
    with pytest.raises(SolverFailed) as e:
        svc.plan(req)
    assert 'Nelder–Mead\'s plan is feasible' in str(e.value)
    with pytest.raises(SolverFailed):                       # cached as such, not as INFEASIBLE
        svc.lookup(svc.resolve(req))


def test_nelder_mead_plan_reports_its_reference_gap_once_known(solved, monkeypatch):
    """The gap is to the yardstick (method 'collocation', cached like every entry)."""
    svc0, first = solved
    good = svc0.cache.get(first.job.problem, 'nelder_mead')

    def collocation_95(grid, starts=(), **kw):          # pretend the optimum is 5 % better
        prof = grid.evaluate(good.current)
        prof.loss = good.loss / 1.05
        return CollocationResult(good.current, prof, 0.1, True, 'fake', 3, 1)

    monkeypatch.setattr(yardstick_mod, 'collocation_optimum', collocation_95)
    svc, _ = make(None, yardstick=False)
    svc.cache.put(first.job.problem, 'nelder_mead', good)
    req = PlanRequest(3000.0, 'intake', 'open')
    assert math.isnan(svc.plan(req).metrics['reference_gap'])
    col = svc.plan(PlanRequest(3000.0, 'intake', 'open', 'collocation'))
    assert col.metrics['reference_gap'] == 0.0
    s = svc.plan(req)
    assert s.metrics['reference_gap'] == pytest.approx(0.05, rel=1e-3)
    assert 'above the reference' in s.message


def test_a_new_plan_carries_its_gap_to_the_real_yardstick(solved):
    """The module's service solved the collocation reference after its Nelder–Mead solve."""
    svc, served = solved
    ref = svc.cache.get(served.job.problem, 'collocation')
    assert ref is not None and ref.status == 'ok'
    gap = served.metrics['reference_gap']
    assert math.isfinite(gap) and gap >= -1e-6      # no plan on this grid beats the optimum
