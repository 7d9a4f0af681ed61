"""The dense plan map (dense_map.py): nodes by continuation, in-between plans re-verified at the
requested speed, the fallback order, polishes, concurrent use.

One small map (nodes 4500, 4750, 5000 rpm, where the 5–95 % limit binds) is
built once for the module by the front end's presolve with a real scheduler
and a cheap Nelder–Mead budget; tests copy its cache folder.
"""
import random
import shutil
import threading

import numpy as np
import pytest

from ctamd_planner import dense_map as dm
from ctamd_planner.cache import PlanCache
from ctamd_planner.dense_map import MapConfig, chains, interpolation_weight
from ctamd_planner.frontend import FrontEndConfig, PlannerFrontEnd
from ctamd_planner.scheduler import SolveScheduler
from ctamd_planner.service import PlannerService, PlanRequest, ServiceConfig
from ctamd_planner.verify import check_samples

BUDGET = 2500
NODES = (4500.0, 4750.0, 5000.0)
MAP = MapConfig(min_rpm=4500.0, max_rpm=5000.0, step_rpm=250.0, polish_evaluations=300, chains=1, refine=False)


class Log(list):
    def __call__(self, msg):
        self.append(msg)

    def info(self, msg, **kw):
        self.append(msg)

    warning = error = info

    def text(self):
        return '\n'.join(self)


def make(cache_dir, map_config=MAP, **cfg):
    log = Log()
    kw = dict(max_evaluations=BUDGET, reference_time_limit=2.0)
    kw.update(cfg)
    svc = PlannerService(None, PlanCache(cache_dir), ServiceConfig(**kw), log=log, map_config=map_config)
    return svc, log


class Inline:
    """A submit that records polishes and runs them when the test says so."""

    def __init__(self):
        self.calls = []

    def __call__(self, key, fn):
        self.calls.append((key, fn))

    def run(self):
        calls, self.calls = self.calls, []
        return [fn() for _, fn in calls]


def presolve(svc, log, workers):
    """The front end's start-up presolve (the map build) on a scheduler of ``workers`` threads."""
    sched = SolveScheduler(svc, workers=workers)
    try:
        PlannerFrontEnd(svc, sched, FrontEndConfig(presolve=True), log).presolve()
    finally:
        sched.shutdown()


@pytest.fixture(scope='module')
def built(tmp_path_factory):
    """The map's cache folder and the presolve log (opening and closing, one chain each)."""
    d = tmp_path_factory.mktemp('map')
    svc, log = make(d)
    presolve(svc, log, workers=2)
    return d, log


@pytest.fixture
def service(built, tmp_path):
    d = shutil.copytree(built[0], tmp_path / 'cache')
    svc, log = make(d)
    svc.map.submit = Inline()
    return svc, log


def job(svc, rpm, direction='open'):
    return svc.resolve(PlanRequest(rpm, 'intake', direction))


# -- configuration ------------------------------------------------------------------------
def test_nodes_and_chains():
    assert MapConfig(500.0, 7000.0, 250.0).nodes()[:3] == (500.0, 750.0, 1000.0)
    assert len(MapConfig(500.0, 7000.0, 250.0).nodes()) == 27
    assert MapConfig(500.0, 1100.0, 250.0).nodes() == (500.0, 750.0, 1000.0, 1100.0)
    assert chains([1.0, 2.0, 3.0, 4.0, 5.0], 2) == [[5.0, 4.0], [3.0, 2.0, 1.0]]
    assert chains([1.0, 2.0], 5) == [[2.0], [1.0]]
    with pytest.raises(ValueError):
        MapConfig(1000.0, 500.0)


def test_interpolation_weight_is_linear_in_the_time_limit():
    assert interpolation_weight(4000.0, 5000.0, 4000.0) == 0.0
    assert interpolation_weight(4000.0, 5000.0, 5000.0) == pytest.approx(1.0)
    # the limit ∝ 1/rpm is halfway at the harmonic mean
    assert interpolation_weight(4000.0, 5000.0, 2 / (1 / 4000 + 1 / 5000)) == pytest.approx(0.5)


# -- building -----------------------------------------------------------------------------
def test_nodes_are_built_by_continuation_fastest_first(built):
    d, log = built
    text = log.text()
    assert 'presolve: 6 plans (map of 3 nodes 4500..5000 rpm x 2 directions' in text
    assert 'presolve done: 6/6 plans' in text
    solves = {d: [m for m in log if m.startswith(f'nelder_mead {d} @ ')] for d in ('open', 'close')}
    for direction in ('open', 'close'):
        assert [m.split(' @ ')[1].split(' rpm')[0] for m in solves[direction]] == ['5000', '4750', '4500']
    opening = solves['open']
    assert 'warm start from generic start' in opening[0]
    assert 'warm start from 5000 rpm' in opening[1] and 'warm start from 4750 rpm' in opening[2]
    # the default model is mirror-symmetric: every closing node is its opening plan mirrored, no solve
    assert all('the opening plan mirrored' in m for m in solves['close']), solves['close']
    svc, _ = make(d)
    assert svc.map.built(job(svc, 4600.0).problem) == 3


def test_a_cache_entry_at_a_node_speed_is_a_built_node(built, tmp_path):
    """Entries installed from elsewhere (a map file) are ordinary cache entries: not solved again."""
    d = shutil.copytree(built[0], tmp_path / 'cache')
    svc, log = make(d)
    presolve(svc, log, workers=1)
    assert svc.stats['solves'] == 0
    assert sum('(nelder_mead, cached)' in m for m in log) == 6


# -- serving between nodes ----------------------------------------------------------------
def test_an_in_between_speed_is_served_interpolated_and_verified_there(service):
    svc, _ = service
    j = job(svc, 4830.0)
    assert svc.lookup(j) is None                     # no exact plan: a full solve would be needed
    s = svc.instant(j)
    assert s is not None and s.from_cache and 'interpolated between the map nodes 4750 and 5000 rpm' in s.note
    assert s.plan.problem.rpm == 4830.0
    served = svc.serve(j, s)                          # the sampled gate at 4830 rpm passes
    m = served.metrics
    assert m['t_5_95'] <= j.problem.t_5_95_limit * (1 + 1e-6)
    assert m['t_5_95_limit'] == pytest.approx(j.problem.t_5_95_limit)
    lo = svc.cache.get(j.problem.replace(rpm=4750.0), 'nelder_mead').loss
    hi = svc.cache.get(j.problem.replace(rpm=5000.0), 'nelder_mead').loss
    assert lo < m['ohmic_loss'] < hi
    assert np.isnan(m['reference_gap'])              # no yardstick yet
    assert len(svc.map.submit.calls) == 1            # its polish is queued
    assert svc.instant(j) is s                       # the same answer until polished, no second polish
    assert len(svc.map.submit.calls) == 1


def test_an_interpolated_shape_failing_at_the_speed_falls_back_in_order(service, monkeypatch):
    svc, _ = service
    prob = job(svc, 4800.0).problem
    node_x = {r: svc.map.node(prob, r).x for r in NODES}
    real = dm.evaluate_x
    allowed = {'nodes': True}

    def only_nodes(shape, x):      # every shape but a node's own fails at the requested speed
        if allowed['nodes'] and any(np.array_equal(x, v) for v in node_x.values()):
            return real(shape, x)
        return None

    monkeypatch.setattr(dm, 'evaluate_x', only_nodes)
    s = svc.instant(job(svc, 4800.0))   # nearer node 4750: slower than the speed needs, fails there
    assert 'the nearer map node 4750 rpm' in s.note or 'covering plan of 5000 rpm' in s.note
    s = svc.instant(job(svc, 4950.0))   # nearer node 5000: faster, valid at 4950
    assert 'the nearer map node 5000 rpm' in s.note and s.plan.problem.rpm == 4950.0
    allowed['nodes'] = False
    s = svc.instant(job(svc, 4960.0))   # no shape passes: the covering rule
    assert 'covering plan of 5000 rpm' in s.note and s.plan.problem.rpm == 4960.0
    check_samples(s.plan.problem, s.plan.sample(20000.0), 'nelder_mead')


def test_without_a_node_around_the_speed_the_covering_rule_serves(service):
    svc, _ = service
    prob = job(svc, 4600.0).problem
    (svc.cache.dir / svc.cache.family(prob, 'nelder_mead') / '4500.000.npz').unlink()   # no lower node
    s = svc.instant(job(svc, 4600.0))
    assert 'covering plan of 4750 rpm' in s.note and s.plan.problem.rpm == 4600.0
    # above every plan there is nothing to cover: a solve is needed
    svc2, _ = make(None)
    assert svc2.instant(job(svc2, 4600.0)) is None


def test_outside_the_map_or_another_method_is_not_interpolated(service):
    svc, _ = service
    assert svc.instant(svc.resolve(PlanRequest(5200.0, 'intake', 'open'))) is None    # above the map
    assert svc.map.serve(svc.resolve(PlanRequest(4800.0, 'intake', 'open', 'reference'))) is None


def test_the_polish_replaces_the_entry_and_is_handed_on(service):
    svc, log = service
    got = []
    svc.map.on_polished = lambda j, s: got.append((j, s))
    j = job(svc, 4870.0)
    first = svc.instant(j)
    out = svc.map.submit.run()
    assert len(out) == 1 and out[0] is not None
    e = svc.cache.get(j.problem, 'nelder_mead')
    assert e is not None and e.status == 'ok' and e.rpm == 4870.0
    assert e.loss <= first.plan.metrics()['ohmic_loss'] * (1 + 1e-9)    # started from the served shape
    (pj, ps), = got
    assert pj is j and not ps.from_cache and ps.plan.problem.rpm == 4870.0
    again = svc.instant(j)           # from now on the polished entry, no new polish
    # a served plan is evaluated 16x finer than the optimiser's grid (its honest metrics): its loss is
    # the entry's grid loss to well within 1 %, and no worse than the in-between plan it replaces
    assert again is not first and again.plan.metrics()['ohmic_loss'] == pytest.approx(e.loss, rel=5e-3)
    assert again.plan.metrics()['ohmic_loss'] <= first.plan.metrics()['ohmic_loss'] * (1 + 1e-9)
    assert svc.map.submit.calls == []
    assert any(m.startswith('polish nelder_mead intake/open @ 4870 rpm') for m in log)


def test_a_polish_in_a_worker_process_gives_the_entry_a_thread_gives(built, tmp_path):
    """map.polish_processes: the polish's Nelder–Mead runs in another process, same result."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    entries = []
    for k, procs in enumerate((None, ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('forkserver')))):
        svc, _ = make(shutil.copytree(built[0], tmp_path / f'cache{k}'))
        svc.map.submit = Inline()
        svc.map.processes = procs
        try:
            j = job(svc, 4870.0)
            svc.instant(j)
            assert svc.map.submit.run()[0] is not None
        finally:
            if procs is not None:
                procs.shutdown()
        entries.append(svc.cache.get(j.problem, 'nelder_mead'))
    a, b = entries
    assert np.array_equal(a.x, b.x) and np.array_equal(a.current, b.current) and a.loss == b.loss
    assert a.evaluations == b.evaluations


def test_concurrent_requests_and_polishes(built, tmp_path):
    d = shutil.copytree(built[0], tmp_path / 'cache')
    svc, log = make(d, MapConfig(4500.0, 5000.0, 250.0, polish_evaluations=60, chains=1, refine=False))
    sched = SolveScheduler(svc, workers=2)
    fe = PlannerFrontEnd(svc, sched, FrontEndConfig(presolve=False), log)
    rng = random.Random(7)
    speeds = [round(rng.uniform(4500.0, 5000.0), 1) for _ in range(24)] * 2
    errors, results = [], []

    def worker(chunk):
        try:
            for r in chunk:
                j = job(svc, r, rng.choice(('open', 'close')))
                s = svc.instant(j)
                results.append((r, s.plan.problem.rpm, svc.serve(j, s).metrics['t_5_95'] <= j.problem.t_5_95_limit))
        except Exception as e:  # noqa: BLE001 - collected for the assertion
            errors.append(e)

    try:
        threads = [threading.Thread(target=worker, args=(speeds[k::4],)) for k in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(120.0)
        assert fe.sched.pool is sched.pool
    finally:
        sched.shutdown()
    assert errors == []
    assert len(results) == len(speeds)
    assert all(a == b and ok for a, b, ok in results)


def test_a_grid_reused_at_another_speed_evaluates_as_a_fresh_one(built):
    """Shapes copies one problem's PhaseGrid/BernsteinShape to other speeds: same profile as new ones."""
    from ctamd_planner.optimiser import BernsteinShape
    from ctamd_planner.phase_plane import PhaseGrid
    svc, _ = make(built[0])
    base = job(svc, 4750.0).problem
    x = svc.map.node(base, 4750.0).x
    shapes = dm.Shapes()
    shapes.at(base, 6)
    for rpm in (4600.0, 4900.0, 6000.0):
        prob = base.replace(rpm=rpm)
        reused = shapes.at(prob, 6)
        fresh = BernsteinShape(PhaseGrid(prob), 6)
        fresh.passes = reused.passes
        a, b = dm.evaluate_x(reused, x), dm.evaluate_x(fresh, x)
        assert a.loss == b.loss and a.t_5_95 == b.t_5_95 and a.violations == b.violations
        assert np.array_equal(a.current, b.current)
        # the served plan's fine grid, kept per problem family, gives the plan a fresh one gives
        from ctamd_planner.plan import plan_from_profile
        p1 = plan_from_profile('nelder_mead', reused.g, a, fine=shapes.fine(prob))
        p2 = plan_from_profile('nelder_mead', fresh.g, b)
        assert p1.problem == p2.problem
        for k in ('t', 'theta', 'omega', 'current', 'voltage'):
            assert np.array_equal(getattr(p1, k), getattr(p2, k)), k


def test_polishes_queued_at_once_are_capped(service):
    """A speed ramp asks for many speeds: beyond max_polishes the served plan stays unpolished, and
    is polished when asked for again once the queue has room."""
    svc, _ = service
    svc.map.cfg = MapConfig(**{**svc.map.cfg.__dict__, 'max_polishes': 2})
    served = [svc.instant(job(svc, r)) for r in (4760.0, 4770.0, 4780.0)]
    assert all(s is not None for s in served)
    assert [k for k, _ in svc.map.submit.calls] == [f'polish:{job(svc, r).key}' for r in (4760.0, 4770.0)]
    assert svc.map.stats['polish_skipped'] == 1
    svc.map.submit.run()
    svc.instant(job(svc, 4780.0))
    assert [k for k, _ in svc.map.submit.calls] == [f'polish:{job(svc, 4780.0).key}']


def test_polished_speeds_become_nodes(service):
    svc, _ = service
    j = job(svc, 4870.0)
    svc.instant(j)
    svc.map.submit.run()                       # 4870 polished: an entry of its own
    s = svc.instant(job(svc, 4900.0))
    assert 'interpolated between the map nodes 4870 and 5000 rpm' in s.note, s.note
    s = svc.instant(job(svc, 4800.0))
    assert 'interpolated between the map nodes 4750 and 4870 rpm' in s.note, s.note


def test_the_second_pass_polishes_the_midpoints_into_nodes(built, tmp_path):
    d = shutil.copytree(built[0], tmp_path / 'cache')
    svc, log = make(d, MapConfig(4500.0, 5000.0, 250.0, polish_evaluations=100, chains=2))
    published = []
    sched = SolveScheduler(svc, workers=2)
    fe = PlannerFrontEnd(svc, sched, FrontEndConfig(presolve=True), log,
                         publish=lambda pair, served: published.append(served))
    try:
        fe.presolve()
    finally:
        sched.shutdown()
    text = log.text()
    assert 'presolve: 10 plans (map of 3 nodes 4500..5000 rpm + 2 midpoints polished x 2 directions' in text
    assert 'presolve done: 10/10 plans' in text and svc.stats['solves'] == 0     # the nodes were cached
    for direction in ('open', 'close'):
        prob = job(svc, 4625.0, direction).problem
        assert {e.rpm for e in svc.cache.entries(prob, 'nelder_mead')} == {4500.0, 4625.0, 4750.0, 4875.0, 5000.0}
    assert published == []                      # the build's polishes are not published
    s = svc.instant(job(svc, 4700.0))
    assert 'between the map nodes 4625 and 4750 rpm' in s.note
