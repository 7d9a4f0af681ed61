"""DriverCore's compiled step against its numpy path (the reference): the same closed loop both
ways gives the same voltages, per-event metrics, counters and log, to rounding."""
import dataclasses

import numpy as np
import pytest

from ctamd_driver import compiled
from ctamd_driver.driver_core import DriverConfig, DriverCore

pytestmark = pytest.mark.skipif(not compiled.available(), reason='numba not installed')


def closed_loop(plans, use_kernel, steps, sim_cfg=None, at=None):
    """(voltages, events, core) of a 16-valve loop; ``at``: {step: fn(sim, core)} run before that step."""
    from ctamd_sim.engine_sim import EngineSim
    cfg = {'sensors.encoder_bits': 14, 'sensors.current_noise': 0.1, 'sensors.measure_velocity': False}
    sim = EngineSim(dict(cfg, **(sim_cfg or {})))
    core = DriverCore(sim.valve_names, sim.suite, DriverConfig())
    if not use_kernel:
        core.compiled = None
    for p in plans:
        core.add_plan(p)
    m, vs, events = sim.measurement, [], []
    for k in range(steps):
        if at and k in at:
            at[k](sim, core)
        v = core.step(m)
        vs.append(v)
        m = sim.step(v)
        events += core.pop_events()
    return np.array(vs), events, core


def assert_same(a, b):
    va, ea, ca = a
    vb, eb, cb = b
    np.testing.assert_allclose(vb, va, rtol=0, atol=1e-9)
    assert len(ea) == len(eb) > 0
    for x, y in zip(ea, eb):
        dx, dy = dataclasses.asdict(x), dataclasses.asdict(y)
        for k, u in dx.items():
            if isinstance(u, float):
                assert u == pytest.approx(dy[k], rel=1e-9, abs=1e-12, nan_ok=True), (x.valve_name, k)
            else:
                assert u == dy[k], (x.valve_name, k)
    assert ca.counters == cb.counters
    assert ca.log == cb.log


def test_the_nominal_loop_is_the_numpy_paths(plans_6000):
    """Two engine cycles at 6000 rpm: every step but the first runs compiled, and nothing differs."""
    steps = 800
    ref = closed_loop(plans_6000, False, steps)
    got = closed_loop(plans_6000, True, steps)
    assert_same(ref, got)
    assert got[2].compiled.steps == steps - 1          # the first step initialises the scheduler (numpy)
    assert ref[2].compiled is None
    for key in ('reference_lift', 'feedback_velocity', 'reference_current', 'output_voltage', 'disturbance'):
        np.testing.assert_allclose(got[2].state[key], ref[2].state[key], rtol=0, atol=1e-12)


def test_a_ramp_a_mismatched_plant_and_a_fault_match_too(plans_6000):
    """A speed ramp (plan locks re-chosen), a mismatched plant (tracking counts) and a stuck valve
    mid-run (missed landing → the numpy path from then on, then back after a reset)."""
    steps = 1400

    def stick(sim, core):
        sim.set_fault('cyl1_intake_a', 'stuck')

    def unstick(sim, core):
        sim.set_fault('cyl1_intake_a', 'none')
        core.reset_faults()
    cfg = {'crank.initial_speed_rpm': 4000.0, 'crank.rate_limit': 40000.0, 'mismatch.Kc': 0.97}
    at = {1: lambda sim, core: (sim.set_speed_command(6000.0), core.set_speed_command(6000.0)),
          500: stick, 900: unstick}
    ref = closed_loop(plans_6000, False, steps, cfg, at)
    got = closed_loop(plans_6000, True, steps, cfg, at)
    assert_same(ref, got)
    k = got[2].compiled
    assert 0 < k.steps < steps - 1 and got[2].counters['faults'] + sum(got[2].supervisor.trip_counts.values()) > 0
    assert any(not e.completed for e in got[1])
