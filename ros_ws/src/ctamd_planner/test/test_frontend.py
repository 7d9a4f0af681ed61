"""PlannerFrontEnd and the converters, in-process: no node, no solve (the baseline and fake futures).

The scheduler is a stand-in whose futures the test completes, so admission
control, timeouts and presolve progress are checked without an optimiser run.
"""
import threading
import time
from concurrent.futures import Future

import numpy as np
import pytest

from ctamd_interfaces.msg import ValveTrajectory
from ctamd_interfaces.srv import PlanTrajectory
from ctamd_planner import converters
from ctamd_planner.errors import Infeasible, InvalidRequest
from ctamd_planner.frontend import FrontEndConfig, PlannerFrontEnd
from ctamd_planner.service import PlannerService, ServiceConfig
from ctamd_planner.solvers import Solved
from ctamd_planner.solvers.baseline import baseline_plan

R = PlanTrajectory.Response


class Log:
    def __init__(self):
        self.lines = []

    def _add(self, level, msg, **kw):
        self.lines.append((level, msg, kw))

    def info(self, msg, **kw):
        self._add('info', msg, **kw)

    def warning(self, msg, **kw):
        self._add('warning', msg, **kw)

    def error(self, msg, **kw):
        self._add('error', msg, **kw)

    def text(self, level=None):
        return '\n'.join(m for lv, m, _ in self.lines if level in (None, lv))


class Scheduler:
    """Futures the test completes; records the jobs submitted."""

    def __init__(self, shared=False):
        self.cancel = threading.Event()
        self.jobs, self.futures, self.shared = [], [], shared

    def submit(self, job):
        f = Future()
        self.jobs.append(job)
        self.futures.append(f)
        return f, self.shared

    def shutdown(self):
        self.cancel.set()


def request(**fields):
    r = PlanTrajectory.Request()
    r.engine_speed_rpm, r.valve_kind, r.direction = 6000.0, 'intake', 'open'
    for k, v in fields.items():
        setattr(r, k, v)
    return r


def make(method='nelder_mead', grid=(), presolve=False, executor_threads=6, request_timeout=30.0, shared=False):
    log = Log()
    svc = PlannerService(config=ServiceConfig(method=method, max_evaluations=100), log=log.info)
    published = []
    fe = PlannerFrontEnd(svc, Scheduler(shared), FrontEndConfig(executor_threads, request_timeout, grid, presolve),
                         log, publish=lambda pair, served: published.append((pair, served)),
                         to_request=converters.plan_request)
    return fe, log, published


def solved_for(job, method="nelder_mead"):
    """A stand-in solve result: the job's baseline plan, labelled ``method``."""
    return Solved(baseline_plan(job.problem), method, False)


def answer_in_thread(fe, req):
    out = {}
    t = threading.Thread(target=lambda: out.setdefault('a', fe.answer(req)))
    t.start()
    return t, out


def wait_for(pred, timeout=10.0):
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout
        time.sleep(0.005)


# -- answers and codes ---------------------------------------------------------------------
def test_the_cheap_path_answers_without_a_solve():
    fe, log, published = make()
    a = fe.answer(request(method='baseline'))
    assert a.code == R.SUCCESS and a.served.solved.method == 'baseline' and not a.from_cache
    assert fe.sched.jobs == [] and fe.stats == {'requests': 1, 'errors': 0, 'from_cache': 0, 'solved': 1,
                                                'shared': 0}
    assert a.message in log.text('info') and ' ms]' in log.text('info')
    assert [pair for pair, _ in published] == [('intake', 'open')]


@pytest.mark.parametrize('fields, code, text', [
    (dict(engine_speed_rpm=float('nan')), R.INVALID_REQUEST, 'engine_speed_rpm must be a finite number'),
    (dict(valve_kind='steam'), R.INVALID_REQUEST, 'valve_kind must be one of'),
    (dict(engine_speed_rpm=50.0), R.INVALID_REQUEST, 'out of range'),
    (dict(method='baseline', topology='single_switch'), R.INFEASIBLE, 'infeasible: current_sign'),
])
def test_failures_are_codes_and_throttled_warnings(fields, code, text):
    fe, log, published = make()
    a = fe.answer(request(**fields))
    assert (a.code, a.served, a.from_cache) == (code, None, False) and text in a.message
    (level, msg, kw), = [ln for ln in log.lines if ln[0] == 'warning']
    assert msg.startswith('request ') and f'-> code {code}: ' in msg and kw == {'throttle_duration_sec': 1.0}
    assert fe.stats['errors'] == 1 and published == []


def test_an_unexpected_error_is_internal_error_and_the_front_end_goes_on():
    fe, log, _ = make()

    def boom(served):
        raise RuntimeError('fill broke')
    a = fe.answer(request(method='baseline'), fill=boom)
    assert a.code == R.INTERNAL_ERROR and a.message == 'internal error: RuntimeError: fill broke'
    assert 'Traceback' in log.text('error')
    assert fe.answer(request(method='baseline')).code == R.SUCCESS


# -- admission control and waiting ---------------------------------------------------------------
def test_admission_keeps_two_executor_threads_for_cached_answers():
    fe, log, _ = make(executor_threads=4)             # 2 may wait on solves
    waiting = [answer_in_thread(fe, request(engine_speed_rpm=rpm)) for rpm in (5000.0, 5100.0)]
    wait_for(lambda: len(fe.sched.futures) == 2)
    busy = fe.answer(request(engine_speed_rpm=5200.0))
    assert busy.code == R.SOLVER_FAILED and 'planner busy: 2 requests already wait' in busy.message
    assert fe.answer(request(method='baseline')).code == R.SUCCESS     # the cache path still answers
    for f, job in zip(fe.sched.futures, fe.sched.jobs):
        f.set_result(solved_for(job))
    for t, out in waiting:
        t.join(10.0)
        assert out['a'].code == R.SUCCESS and out['a'].served.solved.method == 'nelder_mead'
    assert fe._waiting == 0


def test_a_solve_longer_than_the_request_timeout_is_solver_failed():
    fe, _, _ = make(request_timeout=0.05)
    a = fe.answer(request(engine_speed_rpm=5000.0))
    assert a.code == R.SOLVER_FAILED and 'still solving after 0.05 s' in a.message
    assert fe._waiting == 0 and not fe.sched.futures[0].done()      # the solve goes on


def test_a_shared_solve_is_counted_and_its_error_is_the_answer():
    fe, _, _ = make(shared=True)
    t, out = answer_in_thread(fe, request(engine_speed_rpm=5000.0))
    wait_for(lambda: fe.sched.futures)
    fe.sched.futures[0].set_exception(Infeasible('total_time', 'too fast'))
    t.join(10.0)
    assert out['a'].code == R.INFEASIBLE and fe.stats['shared'] == 1


def test_wait_idle_waits_for_running_answers():
    fe, _, _ = make()
    t, out = answer_in_thread(fe, request(engine_speed_rpm=5000.0))
    wait_for(lambda: fe.sched.futures)
    assert not fe.wait_idle(0.05)
    fe.sched.futures[0].set_result(solved_for(fe.sched.jobs[0]))
    assert fe.wait_idle(10.0)
    t.join(10.0)
    fe.close()
    assert fe.sched.cancel.is_set()


# -- publishing ------------------------------------------------------------------------------
def test_each_pair_publishes_only_a_new_plan():
    fe, log, published = make()
    for fields in (dict(), dict(), dict(valve_kind='exhaust'), dict(direction='close'), dict(sample_rate_hz=40000.0),
                   dict(), dict(valve_kind='exhaust')):
        assert fe.answer(request(method='baseline', **fields)).code == R.SUCCESS
    pairs = [(pair, s.job.rate) for pair, s in published]
    assert pairs == [(('intake', 'open'), 20000.0), (('exhaust', 'open'), 20000.0), (('intake', 'close'), 20000.0),
                     (('intake', 'open'), 40000.0), (('intake', 'open'), 20000.0)]


def test_a_publish_failure_does_not_lose_the_answer():
    fe, log, _ = make()

    def broken(pair, served):
        raise OSError('no publisher')
    fe.publish = broken
    assert fe.answer(request(method='baseline')).code == R.SUCCESS
    assert 'publish failed: OSError: no publisher' in log.text('error')


# -- presolve ----------------------------------------------------------------------------------
def test_presolve_logs_its_progress():
    fe, log, _ = make(grid=(3000.0, 6000.0, 6000.0))
    th = threading.Thread(target=fe.presolve)
    th.start()
    for i in range(4):
        wait_for(lambda: len(fe.sched.futures) > i)
        job = fe.sched.jobs[i]
        if i == 1:
            fe.sched.futures[i].set_exception(Infeasible('total_time', 'too fast'))
        else:
            fe.sched.futures[i].set_result(solved_for(job))
    th.join(10.0)
    text = log.text()
    assert 'presolve: 4 plans (2 speeds x 2 directions, method nelder_mead)' in text
    assert [(j.rpm, j.direction) for j in fe.sched.jobs] == [(6000.0, 'open'), (6000.0, 'close'),
                                                             (3000.0, 'open'), (3000.0, 'close')]
    assert 'presolve 1/4: open @ 6000 rpm: ' in text and '(nelder_mead, ' in text
    assert 'presolve 2/4: close @ 6000 rpm: code 2: infeasible: total_time: too fast' in log.text('warning')
    assert 'presolve done: 3/4 plans in ' in text


def test_presolve_of_answered_speeds_says_cached_and_stops_on_shutdown():
    fe, log, _ = make(method='baseline', grid=(6000.0,), presolve=True)
    fe.start()
    fe._presolve_thread.join(10.0)
    assert 'presolve 2/2: close @ 6000 rpm: ' in log.text() and '(baseline, cached)' in log.text()
    assert 'presolve done: 2/2 plans' in log.text()
    fe, log, _ = make(grid=(6000.0,))
    fe.close()
    fe.presolve()
    assert 'presolve done' not in log.text() and fe.sched.jobs == []


# -- converters ----------------------------------------------------------------------------------
def test_converters_round_trip_a_served_plan():
    fe, _, _ = make()
    msg = ValveTrajectory()
    a = fe.answer(request(method='baseline', valve_kind='exhaust', sample_rate_hz=10000.0),
                  fill=lambda served: converters.fill_trajectory(msg, served, msg.header.stamp))
    s = a.served
    assert (msg.valve_kind, msg.direction, msg.method, msg.topology) == ('exhaust', 'open', 'baseline', 'h_bridge')
    assert msg.engine_speed_rpm == 6000.0 and msg.sample_period == pytest.approx(1e-4)
    assert msg.params_digest == s.job.problem.suite.digest()
    for k in converters.SAMPLED:
        assert np.array_equal(np.asarray(getattr(msg, k)), s.samples[k])
    assert msg.metrics.ohmic_loss == s.metrics['ohmic_loss'] and msg.metrics.current_sign == 2
    assert msg.metrics.switches_needed == 4 and msg.metrics.evaluations == 0
    resp = converters.fill_response(PlanTrajectory.Response(), a)
    assert (resp.code, resp.message, resp.from_cache) == (R.SUCCESS, a.message, False)
    assert resp.provisional is False
    s.solved.plan.extra['provisional'] = True        # the map's fallback / unpolished in-between plan
    assert converters.fill_response(PlanTrajectory.Response(), a).provisional is True


def test_converters_of_a_failure_and_of_a_default_request():
    fe, _, _ = make()
    resp = PlanTrajectory.Response()
    resp.trajectory.time = [0.0, 1.0]
    resp = converters.fill_response(resp, fe.answer(PlanTrajectory.Request()))     # all fields at 0 / ''
    assert resp.code == R.INVALID_REQUEST and 'engine_speed_rpm must be > 0' in resp.message
    assert len(resp.trajectory.time) == 0 and not resp.from_cache and not resp.provisional
    with pytest.raises(InvalidRequest) as e:
        converters.plan_request(request(direction='sideways'))
    assert e.value.field == 'direction'


class _SlowDict(dict):
    """A stats dict that yields the GIL between the read and the write of ``+= 1``: without a lock,
    another thread's update in between is lost."""

    def __setitem__(self, key, value):
        time.sleep(0.0005)
        super().__setitem__(key, value)


def test_stats_counted_from_many_threads_lose_nothing():
    fe, _log, _pub = make()
    fe.stats = _SlowDict(fe.stats)
    bad = request(engine_speed_rpm=-1.0)           # INVALID_REQUEST: answered at once, counted twice
    threads = [threading.Thread(target=lambda: [fe.answer(bad) for _ in range(20)]) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert (fe.stats['requests'], fe.stats['errors']) == (160, 160)
