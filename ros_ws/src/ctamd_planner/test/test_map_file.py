"""The plan map file: round trip, torn and foreign files, chains, installing into a planner's cache."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from ctamd_model import load_suite
from ctamd_planner.cache import Entry, PlanCache, planner_version
from ctamd_planner.map_build import ChainSpec, MapSpec, solve_chain
from ctamd_planner.map_file import ARRAYS_FILE, META_FILE, MapFileError, MapMeta, MapPoint, PlanMap, install
from ctamd_planner.request import PlanRequest
from ctamd_planner.service import PlannerService, ServiceConfig

BUDGET = 200          # Nelder–Mead evaluations: the install tests need a plan, not a good one


def _meta(**kw):
    base = dict(planner_version=planner_version(), model_file='', model_digest=load_suite('').digest(),
                method='nelder_mead', yardstick='reference', speeds=(3000.0, 4000.0), bus_voltages=(24.0,),
                gas_forces=(0.0,), kinds=('intake',), directions=('open',), max_evaluations=BUDGET,
                hump_velocity=0.12, time_margin=ServiceConfig.time_margin, created=1.0)
    base.update(kw)
    return MapMeta(**base)


def _synthetic_map() -> PlanMap:
    rng = np.random.default_rng(7)
    meta = _meta()
    pts, ents, refs = [], [], []
    for rpm, status in ((3000.0, 'ok'), (4000.0, 'infeasible')):
        ok = status == 'ok'
        pts.append(MapPoint(rpm, 24.0, 0.0, 'intake', 'open', 'nelder_mead', status,
                            limit='' if ok else 't_5_95', message='' if ok else 'too fast',
                            loss=rng.random() if ok else math.nan, evaluations=int(rng.integers(10, 99)),
                            reference_loss=rng.random() if ok else math.nan, model_digest=meta.model_digest,
                            family='f' * 24))
        ents.append(Entry(rpm, 'nelder_mead', status, rng.random(490) if ok else None,
                          rng.random(13) if ok else None, loss=pts[-1].loss, evaluations=pts[-1].evaluations,
                          budget=BUDGET, limit=pts[-1].limit, message=pts[-1].message))
        refs.append(Entry(rpm, 'reference', 'ok', rng.random(490), None, loss=1.0) if ok else None)
    return PlanMap(meta, pts, ents, refs)


def test_round_trip(tmp_path):
    pm = _synthetic_map()
    d = pm.save(tmp_path / 'map')
    json.loads((d / META_FILE).read_text(), parse_constant=lambda c: pytest.fail(f'{c} in strict JSON'))
    back = PlanMap.load(d)
    assert back.meta == pm.meta and back.meta.digest() == pm.meta.digest()
    for a, b in zip(back.points, pm.points):
        for f in dataclasses.fields(MapPoint):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            assert va == vb or (isinstance(va, float) and math.isnan(va) and math.isnan(vb)), f.name
    for a, b in zip(back.entries + back.references, pm.entries + pm.references):
        assert (a is None) == (b is None)
        if a is None:
            continue
        assert a.meta() == b.meta() or (math.isnan(a.loss) and math.isnan(b.loss))
        for k in ('current', 'x'):
            va, vb = getattr(a, k), getattr(b, k)
            assert (va is None and vb is None) or np.array_equal(va, vb), k


def test_torn_or_foreign_files_are_refused(tmp_path):
    pm = _synthetic_map()
    d = pm.save(tmp_path / 'map')
    other = dataclasses.replace(pm, entries=[pm.entries[0], dataclasses.replace(pm.entries[0], rpm=4000.0)])
    other.save(tmp_path / 'other')
    (d / ARRAYS_FILE).write_bytes((tmp_path / 'other' / ARRAYS_FILE).read_bytes())   # a mixed copy
    with pytest.raises(MapFileError, match='torn or mixed'):
        PlanMap.load(d)
    with pytest.raises(MapFileError, match='cannot read'):
        PlanMap.load(tmp_path / 'missing')
    doc = json.loads((tmp_path / 'other' / META_FILE).read_text())
    doc['meta']['speeds'] = [3000.0, 4500.0]           # edited without its digest
    (tmp_path / 'other' / META_FILE).write_text(json.dumps(doc))
    with pytest.raises(MapFileError, match='digest'):
        PlanMap.load(tmp_path / 'other')


@pytest.mark.parametrize('bad', [dict(schema=2), dict(speeds=()), dict(speeds=(3000.0, -1.0)),
                                 dict(gas_forces=(math.nan,)), dict(kinds=('diesel',)), dict(method=''),
                                 dict(max_evaluations=0), dict(time_margin=0.5)])
def test_meta_is_validated(bad):
    with pytest.raises(MapFileError):
        _meta(**bad)


def test_meta_digest_covers_axes_not_creation_time():
    assert _meta().digest() == _meta(created=99.0).digest()
    assert _meta().digest() != _meta(bus_voltages=(36.0,)).digest()


def test_chains_solve_each_problem_once():
    spec = MapSpec((3000.0, 2000.0), (24.0, 36.0), (0.0, 150.0), ('intake', 'exhaust'), ('open', 'close'))
    series = spec.labelled()
    # a gas force only on exhaust opening: 2 buses x (4 pairs without gas + 1 with)
    assert len(series) == 10 and all(g == 0 or (k, d) == ('exhaust', 'open') for _, g, k, d in series)
    chains = spec.chains()
    # without gas exhaust is the intake problem: 2 buses x (2 directions + the gas chain)
    assert len(chains) == 6 and {c.kind for c in chains if c.gas_force == 0} == {'intake'}
    assert all(c.speeds == (2000.0, 3000.0) for c in chains)


def _chain(speeds=(3000.0, 3500.0), bus=24.0) -> ChainSpec:
    return ChainSpec('', bus, 0.0, 'intake', 'open', speeds, 'nelder_mead', '', BUDGET, 0.12,
                     ServiceConfig.time_margin, 5.0, 600.0)


def _map_of(res) -> PlanMap:
    meta = _meta(yardstick='', speeds=res.spec.speeds, bus_voltages=(res.spec.bus_voltage,))
    return PlanMap(meta, res.points, res.entries, res.references)


def _service(**model) -> PlannerService:
    return PlannerService(load_suite('', model or None), PlanCache(None), ServiceConfig(max_evaluations=BUDGET))


def test_install_serves_the_map_from_the_cache(tmp_path):
    res = solve_chain(_chain())
    assert [p.status for p in res.points] == ['ok', 'ok']
    pm = _map_of(res)
    svc = PlannerService(load_suite(''), PlanCache(tmp_path / 'cache'), ServiceConfig(max_evaluations=BUDGET))
    rep = install(pm, svc)
    assert rep.installed == 2 and not rep.skipped, rep.summary()
    for p in res.points:
        s = svc.lookup(svc.resolve(PlanRequest(p.rpm)))
        assert s is not None and s.from_cache and s.method == 'nelder_mead'
        assert s.plan.metrics()['ohmic_loss'] == pytest.approx(p.loss, rel=1e-12)
    assert svc.stats['solves'] == 0
    assert not list((tmp_path / 'cache').rglob('*.npz'))          # installed in memory: the map is the source
    again = install(pm, svc)
    assert again.installed == 0 and again.skipped == {'already in the cache': 2}


def test_install_skips_what_does_not_match_with_the_reason():
    pm = _map_of(solve_chain(_chain(speeds=(3000.0,))))
    other = _service(actuator={'R': 1.1 * load_suite('').actuator.R})
    rep = install(pm, other)
    assert rep.installed == 0 and 'model digest mismatch' in rep.summary()
    hump = PlannerService(load_suite(''), PlanCache(None), ServiceConfig(max_evaluations=BUDGET, hump_velocity=0.13))
    assert install(pm, hump).skipped == {'problem settings differ (e.g. hump_velocity, time_margin)': 1}
    margin = PlannerService(load_suite(''), PlanCache(None), ServiceConfig(max_evaluations=BUDGET, time_margin=0.01))
    assert install(pm, margin).skipped == {'problem settings differ (e.g. hump_velocity, time_margin)': 1}
    slow = PlannerService(load_suite(''), PlanCache(None), ServiceConfig(max_evaluations=BUDGET,
                                                                           max_speed_rpm=2000.0))
    assert 'not a request this node accepts' in install(pm, slow).summary()


def test_a_bus_voltage_point_serves_the_request_with_that_override():
    res = solve_chain(_chain(speeds=(3000.0,), bus=36.0))
    assert res.points[0].status == 'ok'
    svc = _service()
    assert install(_map_of(res), svc).installed == 1
    assert svc.lookup(svc.resolve(PlanRequest(3000.0))) is None           # the node's own 24 V: not in the map
    s = svc.lookup(svc.resolve(PlanRequest(3000.0, bus_voltage=36.0)))
    assert s is not None and s.from_cache


def test_an_unsolvable_chain_is_recorded_with_its_limit_and_served_as_infeasible():
    spec = dataclasses.replace(_chain(speeds=(5000.0, 6000.0), bus=3.0), reference_time_limit=3.0)
    res = solve_chain(spec)
    assert [(p.status, p.limit) for p in res.points] == [('infeasible', 'bus_voltage')] * 2
    assert 'already infeasible at 5000 rpm' in res.points[1].message      # known without a solve
    assert all(e is not None and e.status == 'infeasible' for e in res.entries)
    assert all(math.isnan(p.loss) for p in res.points)
    svc = _service()
    assert install(_map_of(res), svc).installed == 2
    from ctamd_planner.errors import Infeasible
    with pytest.raises(Infeasible, match='bus_voltage'):
        svc.lookup(svc.resolve(PlanRequest(6000.0, bus_voltage=3.0)))
    assert svc.stats['solves'] == 0


def test_the_gap_is_to_the_yardstick_and_plotted(tmp_path):
    # the yardstick's plumbing with a cheap one: the method against itself has a gap of exactly 0
    res = solve_chain(dataclasses.replace(_chain(speeds=(3000.0,)), yardstick='nelder_mead'))
    p = res.points[0]
    assert p.status == 'ok' and p.reference_loss == p.loss and p.gap == 0.0
    assert res.references[0] is not None and res.references[0].current is not None
    from ctamd_planner.map_plots import write_plots
    names = [f.name for f in write_plots(_map_of(res), tmp_path)]
    assert names == ['loss_vs_speed.png', 'loss_heatmap.png', 'gap_vs_speed.png']
