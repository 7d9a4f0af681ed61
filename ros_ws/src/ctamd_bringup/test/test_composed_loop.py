"""ComposedLoop (driver + plant compiled in one loop) against the plain loop of the separate cores:
the same profile both ways gives the same per-event metrics (to 1e-9), measurements and energies."""
import dataclasses

import numpy as np
import pytest

from ctamd_bringup import composed_loop

pytestmark = pytest.mark.skipif(composed_loop._run is None, reason='numba not installed')


@pytest.fixture(scope='module')
def plans():
    pytest.importorskip('ctamd_planner.optimiser')
    from ctamd_driver.plans import Plan
    from ctamd_model import SuiteParams
    from ctamd_testing.plans import plans_dir, solved_plan
    out = []
    for d in ('open', 'close'):
        base = Plan.from_arrays(**solved_plan(SuiteParams(), 6000.0, d, 'intake', cache_dir=plans_dir()))
        out += [base, dataclasses.replace(base, valve_kind='exhaust')]
    return out


def make(plans):
    from ctamd_driver.driver_core import DriverConfig, DriverCore
    from ctamd_sim.engine_sim import EngineSim
    sim = EngineSim({'sensors.encoder_bits': 14, 'sensors.current_noise': 0.1, 'sensors.measure_velocity': False,
                     'crank.rate_limit': 40000.0})
    core = DriverCore(sim.valve_names, sim.suite, DriverConfig())
    for p in plans:
        core.add_plan(p)
    return sim, core


# the profile: a speed step down and back up, and a stuck valve (missed landing, fault, reset) in between
def actions(k, sim, core):
    if k == 300:
        sim.set_speed_command(4500.0)
        core.set_speed_command(4500.0)
    if k == 700:
        sim.set_fault('cyl3_exhaust_a', 'stuck')
    if k == 1500:
        sim.set_fault('cyl3_exhaust_a', 'none')
        core.reset_faults()
    if k == 1700:
        sim.set_speed_command(6000.0)
        core.set_speed_command(6000.0)


STEPS = 2400
ACTION_STEPS = (300, 700, 1500, 1700)


def plain(plans):
    sim, core = make(plans)
    m, events = sim.measurement, []
    for k in range(STEPS):
        actions(k, sim, core)
        m = sim.step(core.step(m))
        events += core.pop_events()
    return sim, core, events


def composed(plans, stop_on_events=True):
    sim, core = make(plans)
    loop = composed_loop.ComposedLoop(core, sim)
    events, k, stops = [], 0, 0
    while k < STEPS:
        actions(k, sim, core)
        nxt = min([a for a in ACTION_STEPS if a > k] + [STEPS])     # the next action, at its step
        done = loop.advance(nxt - k, stop_on_events=stop_on_events)
        assert 1 <= done <= nxt - k
        new = core.pop_events()
        if done < nxt - k:
            stops += 1
            assert new, 'advance stops early only after a step that finished a transition'
        k += done
        events += new
    return sim, core, events, loop, stops


def same_events(ea, eb):
    assert len(ea) == len(eb) > 0
    for x, y in zip(ea, eb):
        dx, dy = dataclasses.asdict(x), dataclasses.asdict(y)
        for key, u in dx.items():
            if isinstance(u, float):
                assert u == pytest.approx(dy[key], rel=1e-9, abs=1e-12, nan_ok=True), (x.valve_name, key)
            else:
                assert u == dy[key], (x.valve_name, key)


@pytest.mark.parametrize('stop_on_events', [True, False])
def test_composed_loop_equals_the_plain_loop(plans, stop_on_events):
    sa, ca, ea = plain(plans)
    sb, cb, eb, loop, stops = composed(plans, stop_on_events)
    same_events(ea, eb)
    assert any(not e.completed for e in ea)              # the stuck valve's missed landing is in both
    assert ca.counters == cb.counters and ca.log == cb.log
    assert (stops > 0) == stop_on_events
    assert loop.compiled_steps > STEPS // 2 and loop.python_steps > 0     # the fault ran the plain loop's steps
    ma, mb = sa.measurement, sb.measurement
    assert ma.step == mb.step == STEPS
    for f in ('theta_m', 'current', 'voltage', 'lift', 'last_impact_velocity', 'impact_count'):
        np.testing.assert_allclose(np.asarray(getattr(mb, f), float), np.asarray(getattr(ma, f), float),
                                   rtol=0, atol=1e-12, equal_nan=True)
    assert ma.crank_angle_deg == pytest.approx(mb.crank_angle_deg, abs=1e-9)
    for f in ('supply', 'ohmic'):
        np.testing.assert_allclose(getattr(sb.energy, f), getattr(sa.energy, f), rtol=1e-12, atol=1e-15)
    assert [(e.step, e.valve, e.contact, e.landing) for e in sa.impacts] == \
        [(e.step, e.valve, e.contact, e.landing) for e in sb.impacts]
    np.testing.assert_allclose([e.velocity for e in sb.impacts], [e.velocity for e in sa.impacts], rtol=1e-12)
    assert len(sa.plant.releases) == len(sb.plant.releases)
