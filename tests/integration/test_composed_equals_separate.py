"""The composed engine equals the separate nodes (issue 11): the main job runs one profile twice,
once with the sim and the driver in lock-step over topics and once with ``--composed``, and the
two bags hold the same per-event metrics (to 1e-9) and the same plant traces.

For one answer both ways, both must see the same plans at the same steps.  The planner answers
when it answers (wall clock), so the run is set up to need one plan per valve kind and
direction, there before the first event: a held speed whose request lands on a presolved grid
speed (2998 rpm + half a 4 rpm deadband = 3000 rpm, also the only prefetch), and the first
opening 1080 crank degrees after the start (60 ms simulated) for the lock-step pair's plan to
arrive in; the composed engine holds its time while a request is in flight.
"""
import math

import numpy as np
import pytest
import yaml

from ctamd_bringup.analysis import load_run
from ctamd_bringup.engine import run_once

PROFILE = '2998:0.16'
END_S = 0.16
SETTLED_S = 0.01        # an event that started this long before the profile's end is reported in both bags


@pytest.fixture(scope='module')
def runs(tmp_path_factory, engine_yaml):
    doc = yaml.safe_load(engine_yaml.read_text())
    drv = doc['driver']['ros__parameters']
    drv['plans'].update(prefetch_rpm=[3000.0], deadband_rpm=4.0)
    drv.setdefault('timing', {})['start_guard_deg'] = 1080.0
    base = tmp_path_factory.mktemp('composed_vs_separate')
    params = base / 'engine.yaml'
    params.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = {}
    for name, composed in (('separate', False), ('composed', True)):
        outcome, bag = run_once(base / name, profile=PROFILE, method='nelder_mead', topology=None, params=params,
                                timeout=900, composed=composed)
        assert outcome == 'done', (name, outcome)
        out[name] = load_run(bag), bag
    return out


def settled(run):
    return sorted((e for e in run.reported if e.t_start <= END_S - SETTLED_S), key=lambda e: (e.t_start, e.valve))


def test_the_two_runs_ran_the_two_ways(runs):
    logs = {name: {p.name for p in (bag.parent / 'logs').iterdir()} for name, (_, bag) in runs.items()}
    assert {'sim.log', 'driver.log'} <= logs['separate'] and 'composed.log' not in logs['separate']
    assert 'composed.log' in logs['composed'] and not {'sim.log', 'driver.log'} & logs['composed']


def test_the_composed_engine_gives_the_same_per_event_metrics_as_the_separate_nodes(runs):
    a, b = settled(runs['separate'][0]), settled(runs['composed'][0])
    assert len(a) >= 40, len(a)              # every valve opened and closed (16 valves, > 1 engine cycle)
    assert {(e.valve, e.direction) for e in a} == {(v, d) for v in runs['separate'][0].valves
                                                   for d in ('open', 'close')}
    assert [(e.valve, e.direction) for e in a] == [(e.valve, e.direction) for e in b]
    for x, y in zip(a, b):
        for f, u in vars(x).items():
            v = getattr(y, f)
            if isinstance(u, float):
                assert (math.isnan(u) and math.isnan(v)) or math.isclose(u, v, rel_tol=1e-9, abs_tol=1e-12), \
                    (x.valve, x.direction, f, u, v)
            else:
                assert u == v, (x.valve, f, u, v)
    assert all(e.ok for e in a)


def test_the_plant_traces_are_the_same_step_for_step(runs):
    (ra, _), (rb, _) = runs['separate'], runs['composed']
    ia = np.unique(ra.t, return_index=True)[1]         # the separate sim re-published its first state
    ib = np.unique(rb.t, return_index=True)[1]
    n = min(ia.size, ib.size)
    assert n >= int(END_S / 50e-6)
    assert np.array_equal(ra.t[ia[:n]], rb.t[ib[:n]])
    for f in ('lift', 'current', 'voltage', 'seated', 'at_stop'):
        assert np.array_equal(getattr(ra, f)[ia[:n]], getattr(rb, f)[ib[:n]]), f
