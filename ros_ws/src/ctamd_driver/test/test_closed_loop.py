"""Closed loop in-process: DriverCore against ctamd_sim's EngineSim at 6000 rpm, real planner plans.

The sim has a 14-bit encoder, 0.1 A rms current noise and no velocity sensor,
so the driver runs on its observer.  Limits at 6000 rpm: 5–95 % ≤ 3.5 ms,
landing ≤ 0.3 m/s; measured ohmic loss within 5 % of the plan (nominal).
"""
import numpy as np
import pytest

from ctamd_driver.driver_core import DriverConfig

from ctamd_driver.timing import TimingParams

from conftest import DISTURBED, DISTURBED_TIMING, closed_loop, print_events

T595_LIMIT = 3.5e-3
LAND_LIMIT = 0.3
ALL16 = None   # EngineSim default: 4 cylinders x 2 intake + 2 exhaust


def _summary(events):
    t = max(e.t_5_95 for e in events)
    v = max(e.landing_velocity for e in events)
    r = [e.ohmic_ratio for e in events]
    return t, v, min(r), max(r)


def test_nominal_plant_meets_limits_and_plan_energy(plans_6000, capsys):
    core, sim, events = closed_loop(plans_6000, cycles=2.6, names=ALL16)
    with capsys.disabled():
        print_events('nominal, 6000 rpm', events)
    assert not core.log or all('fault' not in line for line in core.log), core.log
    kinds = {(e.valve_name, e.direction) for e in events}
    assert len(kinds) == 2 * sim.n_valves             # every valve opened and closed at least once
    for e in events:
        assert e.completed and e.within_limits, e
        assert e.t_5_95 <= T595_LIMIT
        assert e.landing_velocity <= LAND_LIMIT
        assert abs(e.ohmic_ratio - 1.0) <= 0.05, (e.valve_name, e.direction, e.ohmic_ratio)
        assert e.max_tracking_error < 0.1e-3
        assert e.late_deg <= 1.0                     # on time within one control step (1.8° at 6000 rpm)
    # every sim landing the driver saw is a landing the sim recorded, at the same velocity
    first = [i for i in sim.impacts if i.landing]
    in_progress = int((core.phase != 0).sum())          # landed at the very end, not yet latched
    assert len(events) <= len(first) <= len(events) + in_progress
    t, v, rmin, rmax = _summary(events)
    with capsys.disabled():
        print(f'  nominal worst: t5-95 {t * 1e3:.3f} ms (margin {100 * (1 - t / T595_LIMIT):.1f} %), '
              f'landing {v:.3f} m/s (margin {100 * (1 - v / LAND_LIMIT):.1f} %), '
              f'loss/plan {rmin:.3f}..{rmax:.3f}')


def test_disturbed_plant_still_meets_limits(plans_6000, capsys):
    """Viscous + Coulomb friction, Kc −10 %, 200 N exhaust gas force at opening — unknown to plan and driver."""
    names = ['cyl1_intake_a', 'cyl1_exhaust_a', 'cyl3_intake_a', 'cyl3_exhaust_a']
    cfg = DriverConfig(timing=TimingParams(**DISTURBED_TIMING))
    core, sim, events = closed_loop(plans_6000, cycles=2.6, sim_config=DISTURBED, names=names, driver_config=cfg)
    with capsys.disabled():
        print_events('disturbed (friction, Kc -10 %, 200 N gas on exhaust opening), 6000 rpm', events)
    # the gas force did act on every exhaust opening: each costs clearly more than an intake opening
    intake_open = max(e.ohmic_loss for e in events if e.valve_kind == 'intake' and e.direction == 'open')
    assert all(e.ohmic_loss > 1.05 * intake_open for e in events if e.valve_kind == 'exhaust' and e.direction == 'open')
    assert {(e.valve_name, e.direction) for e in events} == {(n, d) for n in names for d in ('open', 'close')}
    for e in events:
        assert e.completed and e.within_limits, e
    t, v, rmin, rmax = _summary(events)
    with capsys.disabled():
        print(f'  disturbed worst: t5-95 {t * 1e3:.3f} ms (margin {100 * (1 - t / T595_LIMIT):.1f} %), '
              f'landing {v:.3f} m/s (margin {100 * (1 - v / LAND_LIMIT):.1f} %), loss/plan {rmin:.3f}..{rmax:.3f}')


@pytest.mark.xfail(strict=True, reason='issue 10, open: the new 20-number Nelder-Mead shape plans a 150 N gas '
                   'opening 64 % above the collocation optimum, and tracked it costs 2.6x its plan (the '
                   'time-domain breakaway segment for the gas case is not built yet)')
def test_a_planned_for_gas_force_halves_the_loss_of_an_unknown_one(plans_6000, plan_cache, capsys):
    """The sim's closed exhaust valve carries a 150 N gas force on its seat (gas.loads_seat, the
    planner's gas model).  Opening on a plan made against it (what the driver's
    exhaust_gas_force_peak asks for) against opening on the nominal plan, the gas unknown."""
    from ctamd_model import SuiteParams
    from conftest import solve_plan
    gas = {'gas.force_peak': 150.0, 'gas.decay': 3e-4, 'gas.loads_seat': True}
    known = solve_plan(SuiteParams(), 6000.0, 'open', 'exhaust', cache_dir=plan_cache, gas_force=150.0,
                       gas_decay=3e-4)
    nominal = [p for p in plans_6000 if not (p.valve_kind == 'exhaust' and p.direction == 'open')]
    names = ['cyl1_intake_a', 'cyl1_exhaust_a']
    cfg = DriverConfig(timing=TimingParams(**DISTURBED_TIMING), gas_force_peak=150.0)   # what the plan counts on
    runs = {}
    for label, plans in (('planned', nominal + [known]), ('unknown', plans_6000)):
        _, _, events = closed_loop(plans, cycles=2.6, sim_config=gas, names=names, driver_config=cfg)
        runs[label] = [e for e in events if e.valve_kind == 'exhaust' and e.direction == 'open']
        with capsys.disabled():
            print_events(f'150 N gas on the seat, {label} to the plan, 6000 rpm', events)
        assert len(runs[label]) >= 2
        for e in events:
            assert e.completed and e.within_limits, (label, e)
    pl, un = runs['planned'], runs['unknown']
    # the plan's current carries the gas: it is tracked closely and costs near what was planned (the
    # valve cracks open during the driver's pre-charge ramp, a little before the plan's t = 0: +24 %
    # here); the nominal plan costs over 3× its plan
    assert all(e.ohmic_ratio <= 1.3 for e in pl), [e.ohmic_ratio for e in pl]
    assert all(e.ohmic_ratio > 2.0 for e in un), [e.ohmic_ratio for e in un]
    assert max(e.max_tracking_error for e in pl) < 0.5 * min(e.max_tracking_error for e in un)
    assert max(e.ohmic_loss for e in pl) < 0.7 * min(e.ohmic_loss for e in un)


def test_learning_lowers_tracking_error_cycle_over_cycle(plans_6000, capsys):
    names = ['cyl1_intake_a', 'cyl1_exhaust_a']
    tp = TimingParams(**DISTURBED_TIMING)
    cfg = DriverConfig(learning=True, timing=tp)
    core, sim, events = closed_loop(plans_6000, cycles=5.6, sim_config=DISTURBED, names=names, driver_config=cfg)
    _, _, off = closed_loop(plans_6000, cycles=5.6, sim_config=DISTURBED, names=names,
                            driver_config=DriverConfig(timing=tp))
    with capsys.disabled():
        print('\nlearning on/off: rms (max) tracking error per cycle, um')
    for n in names:
        for d in ('open', 'close'):
            on = [e for e in events if e.valve_name == n and e.direction == d]
            of = [e for e in off if e.valve_name == n and e.direction == d]
            rms = [e.rms_tracking_error for e in on]
            rms_off = [e.rms_tracking_error for e in of]
            with capsys.disabled():
                print(f'  {n:15s} {d:5s} on  ' + ' '.join(f'{e.rms_tracking_error * 1e6:5.1f}'
                                                         f'({e.max_tracking_error * 1e6:4.0f})' for e in on)
                      + '\n  ' + ' ' * 22 + 'off ' + ' '.join(f'{e.rms_tracking_error * 1e6:5.1f}'
                                                            f'({e.max_tracking_error * 1e6:4.0f})' for e in of))
            assert len(rms) >= 4
            # falls cycle over cycle until it nears the noise floor (then holds within ±20 %)
            assert rms[1] < 0.8 * rms[0], rms
            assert all(b <= a * 1.20 for a, b in zip(rms, rms[1:])), rms
            assert rms[-1] < 0.7 * rms[0]
            assert rms[-1] < 0.7 * rms_off[-1]            # and not by chance: without learning it stays
    for e in events:
        assert e.within_limits, e


@pytest.mark.parametrize('topology', ['single_switch'])   # the 1-switch drive: one sign + a clamp
def test_one_sign_drives(plan_cache, topology, capsys):
    """One-sign topologies: the driver never asks for the other current sign, the limits hold, and the
    per-event supply energy (topology-aware) matches the sim's own bus energy."""
    pytest.importorskip('ctamd_planner.optimiser')
    from ctamd_model import DriveParams, SuiteParams
    from conftest import solve_plan
    suite = SuiteParams(drive=DriveParams(topology=topology))
    plans = []
    for d in ('open', 'close'):
        for kind in ('intake', 'exhaust'):
            p = solve_plan(suite, 6000.0, d, 'intake', cache_dir=plan_cache)
            p.valve_kind = kind
            plans.append(p)
    names = ['cyl1_intake_a', 'cyl1_exhaust_a']
    refs = []

    def hook(k, core, sim, m, v):
        refs.append(core.state['reference_current'].copy() if core.state else np.zeros(2))
        return v
    core, sim, events = closed_loop(plans, 2.6, sim_config={'drive.topology': topology}, names=names,
                                    driver_config=DriverConfig(), hook=hook, suite=suite, settle=True)
    with capsys.disabled():
        print_events(f'{topology}, nominal, 6000 rpm', events)
    assert np.max(np.array(refs)) <= 0.0                     # I* never of the wrong sign
    for e in events:
        assert e.completed and e.within_limits, e
        assert abs(e.ohmic_ratio - 1.0) <= 0.05
    bus = float(np.sum(sim.energy.supply))
    ours = sum(e.supply_energy for e in events)
    with capsys.disabled():
        print(f'  supply energy: events {ours:.3f} J, sim bus {bus:.3f} J; sim clamp {np.sum(sim.energy.clamp):.3f} J, '
              f'ohmic {sum(e.ohmic_loss for e in events):.3f} J')
    assert ours == pytest.approx(bus, rel=0.05)


def test_half_lift_lands_at_the_commanded_crank_angle(plans_6000, capsys):
    """Closed loop: the measured lift passes half lift at the commanded angles (within a step's crank travel)."""
    from ctamd_driver.timing import TimingParams, build_valve_timing
    names = ['cyl1_intake_a', 'cyl3_exhaust_a']
    trace = []

    def hook(k, core, sim, m, v):
        trace.append((float(m.crank_angle_deg), np.asarray(m.lift, dtype=float).copy()))
        return v
    core, sim, events = closed_loop(plans_6000, cycles=2.6, names=names, hook=hook)
    crank = np.unwrap(np.deg2rad([c for c, _ in trace]), period=4 * np.pi)
    crank = np.rad2deg(crank)
    lift = np.array([x for _, x in trace])
    half = 0.5 * sim.params.full_lift
    tm = build_valve_timing(names, TimingParams())
    step_deg = 6 * 6000.0 * sim.dt
    with capsys.disabled():
        print('\nhalf-lift crossings vs commanded angle (crank deg):')
    for i, t in enumerate(tm):
        y = lift[:, i] - half
        idx = np.flatnonzero(np.sign(y[1:]) != np.sign(y[:-1]))
        assert len(idx) >= 3
        for j in idx:
            a = crank[j] + (crank[j + 1] - crank[j]) * (0 - y[j]) / (y[j + 1] - y[j])
            rising = y[j + 1] > y[j]
            target = t.open_deg if rising else t.close_deg
            err = (a - target + 360) % 720 - 360
            with capsys.disabled():
                print(f'  {t.name:15s} {"open " if rising else "close"} at {a % 720:7.2f} (commanded {target:6.1f}, '
                      f'error {err:+.2f})')
            assert abs(err) <= step_deg, (t.name, rising, a % 720, target)
