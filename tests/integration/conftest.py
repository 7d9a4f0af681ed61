"""Whole-suite runs through the bringup's own supervisor (the main job's code path).

Each test run gets its own ROS_DOMAIN_ID and discovery confined to localhost.
The planner's plans are kept in one folder between runs
(ctamd_testing.plans.planner_cache), so the speed grid is solved once.
"""
import pytest
import yaml

pytest.importorskip('rclpy')
pytest.importorskip('ctamd_interfaces.msg')

from ctamd_bringup.suite import default_params_file  # noqa: E402
from ctamd_testing.domain import free_domain, release  # noqa: E402
from ctamd_testing.plans import planner_cache  # noqa: E402

GRID = [1500.0, 3000.0, 6000.0]
LOADED_HOST_WATCHDOG_S = 60.0


@pytest.fixture(autouse=True)
def ros_domain(monkeypatch):
    d = free_domain()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SYSTEM_DEFAULT')   # with the loopback profile (env.sh)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(d))
    yield d
    release(d)


@pytest.fixture(scope='session')
def plan_cache():
    return planner_cache('integration')


@pytest.fixture(scope='session')
def engine_yaml(tmp_path_factory, plan_cache):
    """The shipped engine YAML with a small speed grid and the session's plan cache."""
    doc = yaml.safe_load(default_params_file().read_text())
    doc['planner']['ros__parameters'].update(speed_grid_rpm=list(GRID), cache_dir=str(plan_cache),
                                             # the dense map over the grid only (4500 rpm solved at start)
                                             map={'min_rpm': min(GRID), 'max_rpm': max(GRID), 'step_rpm': 1500.0})
    doc['driver']['ros__parameters']['plans']['prefetch_rpm'] = list(GRID)
    # Wall-clock watchdogs far above any stall a loaded CI machine causes: the runs are in
    # lock-step simulated time, so a slow host must only make them slower, never different.
    doc['sim']['ros__parameters']['watchdog_timeout'] = LOADED_HOST_WATCHDOG_S
    doc['driver']['ros__parameters'].setdefault('supervisor', {})['stale_timeout_s'] = LOADED_HOST_WATCHDOG_S
    out = tmp_path_factory.mktemp('engine') / 'engine.yaml'
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out
