"""A small plan map built on a real dask.distributed LocalCluster equals the one of the local process pool.

The cluster runs 2 worker processes on loopback only (no dashboard).  Both
executors get the same chains; a chain depends only on its spec, so the maps
must agree point by point: statuses, metrics to 1e-12 and the plan data bit
for bit (wall times aside).
"""
from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
import pytest

from ctamd_planner.map_build import MapSpec, build_map
from ctamd_planner.map_file import MapPoint

distributed = pytest.importorskip('distributed')

# 3 speeds x 1 bus voltage x 1 kind x both directions (2 chains, one per worker), a small budget
SPEC = MapSpec(speeds=(2500.0, 4000.0, 5500.0), bus_voltages=(24.0,), gas_forces=(0.0,), kinds=('intake',),
               directions=('open', 'close'), max_evaluations=300)
TIMING = {'wall_time'}


def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-12 * max(1.0, abs(b))
    return a == b


def test_dask_local_cluster_gives_the_same_map_as_local_processes():
    with ProcessPoolExecutor(max_workers=2, mp_context=get_context('spawn')) as ex:
        local = build_map(SPEC, ex)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host='127.0.0.1',
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        seen = []
        dask = build_map(SPEC, client.get_executor(), lambda n, total, r, t: seen.append((n, total)))
        assert len(client.scheduler_info()['workers']) == 2
    assert seen == [(1, 2), (2, 2)]
    assert local.meta.digest() == dask.meta.digest()
    assert len(local.points) == len(dask.points) == 6
    assert sum(p.status == 'ok' for p in local.points) >= 4, [(p.rpm, p.status, p.message) for p in local.points]
    for a, b in zip(local.points, dask.points):
        for f in dataclasses.fields(MapPoint):
            if f.name not in TIMING:
                assert _close(getattr(a, f.name), getattr(b, f.name)), (f.name, a, b)
    for a, b in zip(local.entries, dask.entries):
        assert (a is None) == (b is None)
        if a is not None:
            assert (a.status, a.evaluations, a.limit) == (b.status, b.evaluations, b.limit)
            for k in ('current', 'x'):
                va, vb = getattr(a, k), getattr(b, k)
                assert (va is None and vb is None) or np.array_equal(va, vb), k


def test_plan_map_runs_its_chains_on_the_scheduler_it_is_given(tmp_path, capsys):
    from ctamd_planner.map_file import PlanMap
    from ctamd_planner.plan_map import main
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host='127.0.0.1',
                                  dashboard_address=None) as cluster:
        rc = main(['--rpm', '3000', '--direction', 'open', '--max-evaluations', '200', '--no-plots',
                   '--scheduler', cluster.scheduler_address, '--out', str(tmp_path / 'map')])
        with distributed.Client(cluster) as client:
            ran = client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.transition_log))
    err = capsys.readouterr().err
    assert rc == 0, err
    assert f'on Dask scheduler {cluster.scheduler_address}' in err and 'chain 1/1' in err, err
    assert ran > 0                                   # the scheduler saw the task
    pm = PlanMap.load(tmp_path / 'map')
    assert [(p.rpm, p.status) for p in pm.points] == [(3000.0, 'ok')]
