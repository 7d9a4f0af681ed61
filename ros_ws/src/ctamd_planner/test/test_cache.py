"""PlanCache: persistence, atomic writes, keys that follow the model, neighbours."""
import dataclasses
import os

import numpy as np
import pytest

from ctamd_model import SuiteParams
from ctamd_planner.cache import Entry, PlanCache, family_key, planner_version
from ctamd_planner.phase_plane import Problem


def _entry(rpm, status='ok', n=5):
    return Entry(rpm, 'nelder_mead', status, current=-np.linspace(1, 2, n), x=np.arange(3.0), loss=0.25,
                 evaluations=100, wall_time=1.5, budget=200, message='m')


def test_roundtrip_through_disk(tmp_path):
    prob = Problem(SuiteParams(), 6000.0)
    PlanCache(tmp_path).put(prob, 'nelder_mead', _entry(6000.0))
    e = PlanCache(tmp_path).get(prob, 'nelder_mead')        # a fresh process: read from disk
    assert e is not None and e.status == 'ok' and e.rpm == 6000.0
    assert np.array_equal(e.current, -np.linspace(1, 2, 5)) and np.array_equal(e.x, np.arange(3.0))
    assert (e.loss, e.evaluations, e.budget, e.message) == (0.25, 100, 200, 'm')
    assert not e.hit_budget
    # nothing but the entry and the family description is left behind (no temp files)
    files = sorted(p.name for p in tmp_path.rglob('*') if p.is_file())
    assert files == ['6000.000.npz', 'family.json']


def test_memory_only_cache_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    c = PlanCache(None)
    prob = Problem(SuiteParams(), 3000.0)
    c.put(prob, 'nelder_mead', _entry(3000.0))
    assert c.get(prob, 'nelder_mead').rpm == 3000.0
    assert list(tmp_path.iterdir()) == []


def test_torn_or_foreign_file_is_missing_not_fatal(tmp_path):
    prob = Problem(SuiteParams(), 6000.0)
    c = PlanCache(tmp_path)
    c.put(prob, 'nelder_mead', _entry(6000.0))
    path = next(tmp_path.rglob('6000.000.npz'))
    path.write_bytes(b'not an npz')
    c2 = PlanCache(tmp_path)
    assert c2.get(prob, 'nelder_mead') is None
    assert c2.errors and '6000.000.npz' in c2.errors[0]
    c2.put(prob, 'nelder_mead', _entry(6000.0))            # overwritten atomically
    assert PlanCache(tmp_path).get(prob, 'nelder_mead').status == 'ok'


def test_keys_follow_the_model_overrides_method_and_version():
    s = SuiteParams()
    base = Problem(s, 6000.0)
    k = family_key(base, 'nelder_mead')
    other_model = SuiteParams.from_dict({'actuator': {'Kc': 1.3}})
    lower_bus = dataclasses.replace(s, drive=dataclasses.replace(s.drive, bus_voltage=12.0))
    variants = [
        family_key(Problem(other_model, 6000.0), 'nelder_mead'),      # a changed YAML
        family_key(Problem(lower_bus, 6000.0), 'nelder_mead'),        # an override
        family_key(base, 'reference'),                                 # another method
        family_key(Problem(s, 6000.0, direction='close'), 'nelder_mead'),
        family_key(Problem(s, 6000.0, hump_velocity=0.1), 'nelder_mead'),
        family_key(base, 'nelder_mead', version='other-planner'),      # another planner version
    ]
    assert len(set(variants + [k])) == len(variants) + 1
    # the speed is not in the family (neighbours share it), it is in the entry key
    assert family_key(Problem(s, 3000.0), 'nelder_mead') == k
    c = PlanCache(None)
    assert c.key(base, 'nelder_mead') != c.key(Problem(s, 3000.0), 'nelder_mead')
    assert planner_version().startswith('0.1.0+')


def test_changed_yaml_never_finds_old_entries(tmp_path):
    c = PlanCache(tmp_path)
    c.put(Problem(SuiteParams(), 6000.0), 'nelder_mead', _entry(6000.0))
    changed = Problem(SuiteParams.from_dict({'limits': {'landing_velocity_max': 0.25}}), 6000.0)
    assert PlanCache(tmp_path).get(changed, 'nelder_mead') is None
    assert PlanCache(tmp_path).entries(changed, 'nelder_mead') == []


def test_nearest_neighbour_in_log_speed(tmp_path):
    s = SuiteParams()
    c = PlanCache(tmp_path)
    for rpm in (1500.0, 3000.0, 6000.0):
        c.put(Problem(s, rpm), 'nelder_mead', _entry(rpm))
    c.put(Problem(s, 5000.0), 'nelder_mead', _entry(5000.0, status='infeasible'))
    c2 = PlanCache(tmp_path)
    near = c2.nearest(Problem(s, 4400.0), 'nelder_mead', lambda e: e.status == 'ok')
    assert near.rpm == 6000.0          # |ln(4400/6000)| < |ln(4400/3000)|, 5000 is not usable
    assert c2.nearest(Problem(s, 4400.0), 'nelder_mead').rpm == 5000.0
    assert c2.nearest(Problem(s, 3000.0), 'nelder_mead').rpm != 3000.0   # never itself
    assert [e.rpm for e in c2.entries(Problem(s, 1.0), 'nelder_mead')] == [1500.0, 3000.0, 5000.0, 6000.0]


def test_concurrent_writers_leave_a_whole_entry(tmp_path):
    import threading
    prob = Problem(SuiteParams(), 6000.0)
    caches = [PlanCache(tmp_path) for _ in range(4)]
    big = [Entry(6000.0, 'nelder_mead', 'ok', current=np.full(20000, float(i)), loss=float(i)) for i in range(4)]
    th = [threading.Thread(target=lambda c=c, e=e: [c.put(prob, 'nelder_mead', e) for _ in range(5)])
          for c, e in zip(caches, big)]
    for t in th:
        t.start()
    for t in th:
        t.join()
    e = PlanCache(tmp_path).get(prob, 'nelder_mead')
    assert e is not None and np.all(e.current == e.loss)     # one writer's entry, whole
    assert not [p for p in tmp_path.rglob('*.tmp')]
    assert os.path.isfile(next(tmp_path.rglob('family.json')))


def test_bad_status_rejected(tmp_path):
    prob = Problem(SuiteParams(), 6000.0)
    c = PlanCache(tmp_path)
    c.put(prob, 'nelder_mead', _entry(6000.0, status='weird'))
    assert PlanCache(tmp_path).get(prob, 'nelder_mead') is None
    with pytest.raises(ValueError):
        Entry.from_file(next(tmp_path.rglob('6000.000.npz')))
