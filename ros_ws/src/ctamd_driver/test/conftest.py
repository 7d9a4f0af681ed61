"""Shared helpers for the ctamd_driver core tests (plain pytest, no rclpy).

Closed-loop tests need ctamd_sim (EngineSim) and ctamd_planner (the real
Nelder–Mead plans); they are skipped when those packages are not importable.
Planner solutions are ctamd_testing's plan fixtures, cached on disk between
runs (scripts/test.sh turns the pytest cache off) and keyed by the model
digest, the request and a hash of the planner's and the model's sources (so a
planner change re-solves, a stale plan is never used).
"""
import dataclasses

import numpy as np
import pytest

from ctamd_model import ActuatorParams, DriveParams, SuiteParams, ValveLimits
from ctamd_model.dynamics import inverse_current
from ctamd_driver.plans import Plan
from ctamd_testing import plans as plan_fixtures


def quintic_plan(kind='intake', direction='open', rpm=6000.0, T=4.5e-3, dt=50e-6, p=None, current=None, **kw):
    """A smooth rest-to-rest plan (not energy-optimal; for validation/scheduling tests) with the current
    the model needs for it (or ``current``) and the default model's digest."""
    p = p or ActuatorParams()
    t = np.arange(0.0, T + dt / 2, dt)
    u = t / T
    s = 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5
    ds = (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / T
    dds = (60 * u - 180 * u ** 2 + 120 * u ** 3) / T ** 2
    a, b = (p.theta_m_seat, p.theta_m_stop) if direction == 'open' else (p.theta_m_stop, p.theta_m_seat)
    th = a + (b - a) * s
    om = (b - a) * ds
    al = (b - a) * dds
    lift = p.r * (th - p.theta_m_seat)
    cur = inverse_current(p, th, al)[0] if current is None else current      # the model's current for it
    volt = -5.0 * np.sin(np.pi * u)
    kw.setdefault('params_digest', SuiteParams(actuator=p).digest())
    return Plan.from_arrays(kind, direction, rpm, t, th, om, al, lift, cur, volt, **kw)


@pytest.fixture
def actuator():
    return ActuatorParams()


@pytest.fixture
def drive():
    return DriveParams()


@pytest.fixture
def limits():
    return ValveLimits()


# -- real plans from ctamd_planner -------------------------------------------------
def solve_plan(suite, rpm, direction, kind='intake', dt=50e-6, cache_dir=None, max_evaluations=20000,
               gas_force=0.0, gas_decay=3e-4):
    """A ctamd_driver Plan from the planner's Nelder–Mead solution (cached in ``cache_dir``); a gas
    force (exhaust opening) is planned against when > 0."""
    return Plan.from_arrays(**plan_fixtures.solved_plan(
        suite, rpm, direction, kind, dt=dt, max_evaluations=max_evaluations, gas_force=gas_force,
        gas_decay=gas_decay, cache_dir=cache_dir))


@pytest.fixture(scope='session')
def plan_cache():
    return plan_fixtures.plans_dir()


@pytest.fixture(scope='session')
def plans_6000(plan_cache):
    """Open and close plans at 6000 rpm for both valve kinds (intake = exhaust without gas)."""
    pytest.importorskip('ctamd_planner.optimiser')
    from ctamd_model import SuiteParams
    suite = SuiteParams()
    out = []
    for d in ('open', 'close'):
        base = solve_plan(suite, 6000.0, d, 'intake', cache_dir=plan_cache)
        out += [base, dataclasses.replace(base, valve_kind='exhaust')]
    return out


NOMINAL_SENSORS = {'sensors.encoder_bits': 14, 'sensors.current_noise': 0.1, 'sensors.measure_velocity': False,
                   'crank.initial_speed_rpm': 6000.0}
DISTURBED = {'friction.viscous': 1e-4, 'friction.coulomb': 0.02, 'mismatch.Kc': 0.9, 'gas.force_peak': 200.0}
# The sim's blow-down window opens 90° after firing TDC; with the default exhaust timing (half-open at
# 120°) a 6000 rpm opening leaves the seat at about TDC, before it.  The disturbed tests move the exhaust
# events 110° later (same 280° spacing) so every exhaust opening starts inside the window and meets the gas.
DISTURBED_TIMING = dict(exhaust_open_deg=230.0, exhaust_close_deg=510.0)


def closed_loop(plans, cycles, sim_config=None, driver_config=None, names=None, hook=None, measure_hook=None,
                steps=None, suite=None, settle=False):
    """Run EngineSim + DriverCore in-process; returns (core, sim, events).

    hook(k, core, sim, measurement, voltage) -> voltage may inspect or alter each step;
    measure_hook(k, core, sim, measurement) -> measurement may alter what the driver sees.
    suite: the driver's model (default: the sim's nominal one); settle: after the run, keep
    stepping (no new transitions) until every valve is at rest, so no event is cut off.
    """
    pytest.importorskip('ctamd_sim.engine_sim')
    from ctamd_sim.engine_sim import EngineSim
    from ctamd_driver.driver_core import DriverConfig, DriverCore
    sc = dict(NOMINAL_SENSORS)
    sc.update(sim_config or {})
    if names:
        sc['valves.names'] = list(names)
    sim = EngineSim(sc)
    core = DriverCore(sim.valve_names, suite or sim.suite, driver_config or DriverConfig())
    for p in plans:
        core.add_plan(p.__class__.from_arrays(p.valve_kind, p.direction, p.engine_speed_rpm, p.time, p.theta_m,
                                              p.omega_m, p.alpha_m, p.lift, p.current, p.voltage, method=p.method,
                                              topology=p.topology, params_digest=p.params_digest,
                                              ohmic_loss=p.ohmic_loss))
    m = sim.measurement
    if steps is None:
        steps = int(round(cycles * 720.0 / (6.0 * sim.engine_speed_rpm) / sim.dt))
    events = []
    for k in range(steps):
        if measure_hook is not None:
            m = measure_hook(k, core, sim, m)
        v = core.step(m)
        if hook is not None:
            v = hook(k, core, sim, m, v)
        m = sim.step(v)
        events += core.pop_events()
    if settle:
        core.set_enabled(False)
        for _ in range(2000):
            if not (core.phase != 0).any() and np.all(np.asarray(m.seated)):
                break
            v = core.step(m)
            m = sim.step(v)
            events += core.pop_events()
    return core, sim, events


def print_events(title, events):
    """One line per (valve kind, direction): worst 5–95 %, landing, loss vs plan, tracking error."""
    print(f'\n{title}  [{len(events)} events]')
    groups = {}
    for e in events:
        groups.setdefault((e.valve_kind, e.direction), []).append(e)
    for (kind, d), es in sorted(groups.items()):
        t = [e.t_5_95 for e in es]
        v = [e.landing_velocity for e in es]
        r = [e.ohmic_ratio for e in es]
        print(f'  {kind:7s} {d:5s} n={len(es):2d}  t5-95 {min(t) * 1e3:.3f}..{max(t) * 1e3:.3f} ms  '
              f'landing {min(v):.3f}..{max(v):.3f} m/s  E {np.mean([e.ohmic_loss for e in es]):.4f} J '
              f'(plan {es[0].planned_ohmic_loss:.4f}; ratio {min(r):.3f}..{max(r):.3f})  '
              f'supply {np.mean([e.supply_energy for e in es]):.3f} J  '
              f'max err {max(e.max_tracking_error for e in es) * 1e6:.0f} um')
