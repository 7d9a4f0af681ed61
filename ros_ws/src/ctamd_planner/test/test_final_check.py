"""One final check for every served plan, and a plan failing it falls back instead of failing.

The served plan is the optimiser's current evaluated 16x finer than its grid
(plan.plan_from_profile); at low speeds that plan runs up to ~0.8 % longer than
the grid says.  Measured at 2626 rpm (map 500–7000 every 250 rpm with refine):
the in-between plan passed the grid re-verification, then failed the sampled
check ("sampled duration 15.27 ms exceeds 15.23 ms") and the request was
SOLVER_FAILED.  Planned with no time margin the same happens at once here: the
map's nodes at 2500 and 2750 rpm are planned to the very limit on the grid, so
the node plan and the in-between plans next to it fail the sampled check.
"""
import shutil

import pytest

from ctamd_planner.cache import PlanCache
from ctamd_planner.dense_map import MapConfig, degree_of, evaluate_x
from ctamd_planner.errors import SolverFailed
from ctamd_planner.frontend import FrontEndConfig, PlannerFrontEnd
from ctamd_planner.plan import plan_from_profile
from ctamd_planner.scheduler import SolveScheduler
from ctamd_planner.service import PlannerService, PlanRequest, ServiceConfig
from ctamd_planner.verify import check_samples, final_check, profile_ok

MAP = MapConfig(min_rpm=2500.0, max_rpm=2750.0, step_rpm=250.0, polish_evaluations=400, chains=1, refine=False)
CFG = dict(max_evaluations=3000, reference_time_limit=2.0, time_margin=0.0)


class Log(list):
    def __call__(self, msg):
        self.append(msg)

    def info(self, msg, **kw):
        self.append(msg)

    warning = error = info


class Inline:
    """A submit that keeps the polishes until the test runs them."""

    def __init__(self):
        self.calls = []

    def __call__(self, key, fn):
        self.calls.append((key, fn))

    def run(self):
        calls, self.calls = self.calls, []
        return [fn() for _, fn in calls]


def make(d, submit=None):
    log = Log()
    svc = PlannerService(None, PlanCache(d), ServiceConfig(**CFG), log=log, map_config=MAP)
    svc.map.submit = submit
    return svc, log


@pytest.fixture(scope='module')
def built(tmp_path_factory):
    d = tmp_path_factory.mktemp('map0')
    svc, log = make(d)
    sched = SolveScheduler(svc, workers=2)
    try:
        PlannerFrontEnd(svc, sched, FrontEndConfig(presolve=True), log).presolve()
    finally:
        sched.shutdown()
    assert svc.map.built(svc.resolve(PlanRequest(2600.0)).problem) == 2, '\n'.join(log)
    return d


@pytest.fixture
def service(built, tmp_path):
    d = tmp_path / 'cache'
    shutil.copytree(built, d)
    inline = Inline()
    svc, log = make(d, inline)
    return svc, log, inline


def test_the_grid_check_passes_where_the_sampled_check_fails(service):
    """The reproduction: the node's plan passes the grid re-verification (a cache hit), then fails the
    samples; before the fix this request was SOLVER_FAILED."""
    svc, _, _ = service
    job = svc.resolve(PlanRequest(2500.0))
    node = svc.map.node(job.problem, 2500.0)
    shape = svc.map.shapes.at(job.problem, degree_of(node.x))
    prof = evaluate_x(shape, node.x)
    assert profile_ok(job.problem, prof)
    plan = plan_from_profile('nelder_mead', shape.g, prof)
    with pytest.raises(SolverFailed, match='sampled duration'):
        check_samples(job.problem, plan.sample(job.rate), 'nelder_mead')
    cached = svc.lookup(job)
    assert cached is not None and cached.from_cache
    with pytest.raises(SolverFailed, match='sampled duration'):
        final_check(job.problem, cached.plan, job.rate)


@pytest.mark.parametrize('rpm', [2500.0, 2501.0, 2502.5])
def test_a_speed_whose_plan_fails_the_final_check_gets_a_checked_fallback(service, rpm):
    svc, _, _ = service
    job = svc.resolve(PlanRequest(rpm))
    served = svc.serve(job, svc.instant(job))        # was SolverFailed('sampled duration ... exceeds ...')
    check_samples(job.problem, served.samples, 'nelder_mead')
    assert served.samples['time'][-1] <= job.problem.total_time_limit * (1 + 1e-3)
    assert served.provisional, served.message          # an exact plan is being made: ask again
    assert 'provisional' in served.message


def test_the_front_end_answers_success_not_solver_failed(service):
    svc, log, inline = service
    sched = SolveScheduler(svc, workers=1)
    try:
        fe = PlannerFrontEnd(svc, sched, FrontEndConfig(presolve=False), log)
        svc.map.submit = inline                       # the front end connected the scheduler: keep the polish
        for rpm in (2500.0, 2501.0):
            a = fe.answer(PlanRequest(rpm))
            assert a.code == 0, a.message
            assert a.served.provisional
    finally:
        sched.shutdown()


def test_the_polish_is_checked_the_same_way_and_then_served_exact(service):
    svc, log, inline = service
    job = svc.resolve(PlanRequest(2501.0))
    first = svc.serve(job, svc.instant(job))
    assert first.provisional
    out = inline.run()
    assert out and out[0] is not None, '\n'.join(log)
    final_check(job.problem, out[0].plan, job.rate)     # what is published passes the same check
    again = svc.serve(job, svc.instant(job))
    assert not again.provisional and 'polished at this speed' in again.message, again.message
    assert again.metrics['ohmic_loss'] <= first.metrics['ohmic_loss'] * (1 + 1e-9)


def test_without_polishes_a_fallback_is_not_provisional(built, tmp_path):
    d = tmp_path / 'cache'
    shutil.copytree(built, d)
    svc, _ = make(d, submit=None)                     # nothing better is coming
    job = svc.resolve(PlanRequest(2501.0))
    served = svc.serve(job, svc.instant(job))
    assert not served.provisional
