"""A provisional plan between real processes: the driver ends up on the exact plan of its speed.

The planner (its own node, a fresh cache, no presolve, the dense map
1500..6000 rpm every 1500 rpm with polishes) first solves the driver's 6000 rpm
prefetch.  The driver is then commanded to 4000 rpm: no map node below is built,
so the interpolation has no lower neighbour and the planner serves the covering
6000 rpm plan re-verified at the requested speed, marked *provisional*, and
polishes that speed in the background.  Measured before this was built: the
driver kept the covering plan for good (311 mJ per transition at a held 6375
rpm against the exact plan's 277.5 mJ).  Now it asks again with back-off and
holds the exact plan of that speed (both directions), no provisional one left.
"""
from __future__ import annotations

import re
import time

import pytest

from conftest import Observer, executable, ros_args
from ctamd_testing.diagnostics import value

VALVES = ['cyl1_intake_a']
TARGET = 4000.0


def _speeds(diag: dict, key: str) -> list[float]:
    plans = value(diag.get('plans', '{}'))
    return list(plans.get(key, [])) if isinstance(plans, dict) else []


def _near(diag, rpm, tol=10.0) -> bool:
    return all(any(abs(s - rpm) <= tol for s in _speeds(diag, f'intake/{d}')) for d in ('open', 'close'))


@pytest.mark.timeout(900)
def test_the_driver_replaces_a_provisional_plan_by_the_exact_one(procs, tmp_path):
    drv, pl = executable('ctamd_driver', 'driver'), executable('ctamd_planner', 'planner')
    if not (drv and pl):
        pytest.skip('ctamd_driver / ctamd_planner are not installed (run scripts/setup.sh)')
    obs = Observer()
    try:
        planner = procs('planner', [pl, '--ros-args', *ros_args({
            'cache_dir': str(tmp_path / 'cache'), 'presolve': False, 'max_evaluations': 3000,
            'map.min_rpm': 1500.0, 'map.max_rpm': 6000.0, 'map.step_rpm': 1500.0,
            'map.polish_evaluations': 800, 'speed_grid_rpm': [6000.0]})])
        driver = procs('driver', [drv, '--ros-args', *ros_args({
            'valve_names': VALVES, 'plans.prefetch_rpm': [6000.0], 'plans.request_timeout': 300.0,
            'plans.retry_min': 0.5, 'plans.retry_max': 4.0, 'diagnostics_period': 0.25})])
        both = (planner, driver)
        obs.wait(lambda: _near(obs.diag, 6000.0), 600, 'the 6000 rpm prefetch', poll=0.5, procs=both)
        obs.wait(lambda: (obs.command(TARGET) or True) and int(obs.diag.get('plans_provisional', 0)) > 0, 120,
                 'a provisional plan for the commanded speed', poll=0.25, procs=both)
        t0 = time.monotonic()
        obs.wait(lambda: _near(obs.diag, TARGET) and obs.diag.get('provisional_held') == '0', 300,
                 'the exact plans replacing the provisional ones', poll=0.25, procs=both)
        diag = dict(obs.diag)
        waited = time.monotonic() - t0
    finally:
        obs.close()
    assert int(diag['provisional_rerequests']) >= 1, diag
    assert int(diag.get('core.rejected_plans', 0)) == 0, diag
    # the planner served the covering plan of 6000 rpm as provisional and then the polished one
    log = planner.log()
    served = re.findall(r'intake/(open|close) @ (\d+(?:\.\d+)?) rpm: .*covering plan of 6000 rpm.*provisional', log)
    assert served, log[-3000:]
    rpm = float(served[0][1])
    assert abs(rpm - TARGET) <= 10.0
    assert re.search(rf'polish nelder_mead intake/open @ {rpm:g} rpm', log), log[-3000:]
    assert re.search(rf'nelder_mead intake/open @ {rpm:g} rpm: .*polished at this speed', log), log[-3000:]
    # what the driver holds at that speed now is the exact one (the provisional one was replaced)
    for d in ('open', 'close'):
        assert _speeds(diag, f'intake/{d}').count(rpm) == 1, diag['plans']
    dlog = driver.log()
    assert 'provisional (asking again for the exact plan)' in dlog
    # one line per 5 s at most (throttled), not one per answer
    assert dlog.count('provisional (asking again') <= 2 + waited / 5.0, (waited, diag)
