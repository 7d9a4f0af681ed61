"""planner_node serving from a plan map: the installed plan_map builds it, the node installs it at start-up.

The map (2 speeds, intake opening, a small budget) is built by the installed
``plan_map`` executable; the node starts with ``map_file`` on an empty cache
and without presolve, so a plan it serves at once can only come from the map.
A second node with another model skips every point (digest mismatch) and
starts anyway.  A map_file that cannot be read is a configuration error (exit 2).
"""
from __future__ import annotations

import subprocess
from contextlib import contextmanager

import pytest

from conftest import Client, NodeProcess, ros_env, unique_domain_id, write_params
from ctamd_planner.map_file import PlanMap
from ctamd_testing.process import find_executable

pytest.importorskip('ctamd_interfaces.srv')
from ctamd_interfaces.srv import PlanTrajectory  # noqa: E402

BUDGET = 300                    # Nelder–Mead evaluations, the map's and the node's (so its entries are final)
SPEEDS = (3000.0, 4500.0)


@pytest.fixture(scope='module')
def plan_map(have_ros, tmp_path_factory):
    exe = find_executable('ctamd_planner', 'plan_map')
    if exe is None:
        pytest.skip('ctamd_planner plan_map is not installed (bash scripts/setup.sh)')
    out = tmp_path_factory.mktemp('plan_map') / 'map'
    r = subprocess.run([str(exe), '--rpm', ','.join(f'{v:g}' for v in SPEEDS), '--direction', 'open',
                        '--max-evaluations', str(BUDGET), '--workers', '2', '--out', str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    pm = PlanMap.load(out)
    assert [p.status for p in pm.points] == ['ok', 'ok'], [p.message for p in pm.points]
    return out, pm


def _node(exe, d, map_dir, model=None):
    domain = unique_domain_id()
    planner = {'cache_dir': str(d / 'cache'), 'map_file': str(map_dir), 'max_evaluations': BUDGET,
               'presolve': False, 'speed_grid_rpm': [3000.0]}
    if model:
        planner.update(model)
    params = write_params(d / 'params.yaml', planner)
    return NodeProcess([str(exe)], ros_env(domain), d / 'planner.log',
                       ros_args=['--params-file', str(params)]), domain


@contextmanager
def _serving(exe, d, map_dir, model=None):
    """A started planner node with the map, its client and its install line ('plan map ... installed')."""
    proc, domain = _node(exe, d, map_dir, model)
    proc.start()
    client = Client(domain)
    try:
        assert client.wait_for_service(30.0), proc.log()
        yield client, proc.wait_for_log(r'plan map .*installed', 10.0)
    finally:
        client.close()
        proc.stop()


def test_the_node_serves_the_map_without_a_solve(have_ros, plan_map, tmp_path):
    out, pm = plan_map
    with _serving(have_ros, tmp_path, out) as (client, line):
        assert '2 plans installed' in line and '0 skipped' in line, line
        for p in pm.points:
            r = client.call(engine_speed_rpm=p.rpm, timeout=60.0)
            assert r.code == PlanTrajectory.Response.SUCCESS, r.message
            m = r.trajectory.metrics
            assert r.from_cache and m.solve_wall_time == 0.0, r.message
            assert r.trajectory.method == 'nelder_mead' and m.evaluations == p.evaluations
            assert m.ohmic_loss == pytest.approx(p.loss, rel=1e-9)


def test_a_map_of_another_model_is_skipped_with_the_reason(have_ros, plan_map, tmp_path):
    out, pm = plan_map
    with _serving(have_ros, tmp_path, out, model={'model': {'actuator': {'R': 0.07}}}) as (_, line):
        assert '0 plans installed' in line and '2 model digest mismatch' in line, line


def test_an_unreadable_map_file_is_a_configuration_error(have_ros, tmp_path):
    proc, _ = _node(have_ros, tmp_path, tmp_path / 'no_such_map')
    proc.start()
    assert proc.wait(60.0) == 2
    assert 'cannot read the plan map' in proc.log()
