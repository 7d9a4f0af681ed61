"""Valve timing: cylinder phases, commanded angles, the crank-angle scheduler."""
import numpy as np
import pytest

from ctamd_driver.timing import (EventScheduler, TimingError, TimingParams, build_valve_timing,
                                 cylinder_offsets, parse_valve_name)

NAMES = [f'cyl{c}_{k}_{x}' for c in (1, 2, 3, 4) for k in ('intake', 'exhaust') for x in 'ab']


def test_firing_order_offsets():
    assert cylinder_offsets((1, 3, 4, 2)) == {1: 0.0, 3: 180.0, 4: 360.0, 2: 540.0}
    with pytest.raises(TimingError):
        cylinder_offsets((1, 1, 2, 3))


def test_valve_names_and_default_angles():
    assert parse_valve_name('cyl3_exhaust_b') == (3, 'exhaust')
    with pytest.raises(TimingError):
        parse_valve_name('valve7')
    tm = {t.name: t for t in build_valve_timing(NAMES)}
    assert tm["cyl1_exhaust_a"].open_deg == 120.0 and tm["cyl1_exhaust_a"].close_deg == 400.0
    assert tm['cyl1_intake_a'].open_deg == 330.0 and tm['cyl1_intake_a'].close_deg == 610.0
    # cylinder 3 fires 180° after cylinder 1, cylinder 2 at 540°
    assert tm['cyl3_intake_b'].open_deg == pytest.approx(510.0)
    assert tm['cyl2_intake_a'].open_deg == pytest.approx((330 + 540) % 720)
    assert tm['cyl2_intake_a'].close_deg == pytest.approx((610 + 540) % 720)
    over = TimingParams(overrides={'cyl1_intake_a': {'open_deg': 340.0}})
    assert {t.name: t for t in build_valve_timing(NAMES, over)}['cyl1_intake_a'].open_deg == 340.0


def test_timing_params_validation():
    with pytest.raises(TimingError):
        TimingParams(open_ref_fraction=1.2)
    with pytest.raises(TimingError):
        TimingParams.from_dict({'exhaust_open': 3})
    with pytest.raises(TimingError):
        TimingParams(intake_open_deg=float('nan'))


def _run(sched, rpm, dt, steps, lead_o, lead_c, latch_closed_fn, latch_open_fn, crank0=0.0):
    """Drive the scheduler with a constant-speed crank; returns events as (step, kind, valve, crank)."""
    out = []
    crank = crank0
    for k in range(steps):
        d = sched.step(crank % 720.0, rpm, dt, lead_o, lead_c, latch_closed_fn(k), latch_open_fn(k))
        for i in np.nonzero(d.start_open)[0]:
            out.append((k, 'open', i, crank, d.event_deg[i], d.late_deg[i]))
        for i in np.nonzero(d.start_close)[0]:
            out.append((k, 'close', i, crank, d.event_deg[i], d.late_deg[i]))
        for i in np.nonzero(d.missed_open)[0]:
            out.append((k, 'missed', i, crank, d.event_deg[i], d.late_deg[i]))
        crank += 6 * rpm * dt
    return out


@pytest.mark.parametrize('rpm', [1500.0, 6000.0])
def test_scheduler_lands_the_reference_lift_at_the_commanded_angle(rpm):
    dt = 50e-6
    tm = build_valve_timing(['cyl1_exhaust_a', 'cyl2_intake_a'])   # cyl2 intake closes at 410 (wraps)
    s = EventScheduler(tm)
    lead_o = np.array([1.6e-3, 2.0e-3])
    lead_c = np.array([1.7e-3, 1.9e-3])
    # Pretend each transition completes instantly: latched state flips at the start.
    state = {'open': np.zeros(2, bool)}
    steps = int(3 * 720 / (6 * rpm * dt))
    crank = 0.0
    hits = []
    for k in range(steps):
        d = s.step(crank % 720, rpm, dt, lead_o, lead_c, ~state['open'], state['open'])
        for i in np.nonzero(d.start_open | d.start_close)[0]:
            lead = lead_o[i] if d.start_open[i] else lead_c[i]
            arrive = crank + lead * 6 * rpm        # crank angle at the reference lift
            hits.append((i, 'open' if d.start_open[i] else 'close', arrive % 720, d.event_deg[i]))
        assert not d.missed_open.any()
        state['open'] = np.where(d.start_open, True, np.where(d.start_close, False, state['open']))
        crank += 6 * rpm * dt
    half_step = 0.5 * 6 * rpm * dt + 1e-9
    # first opening lies >= start_guard ahead: cyl1 exhaust opens at 130 (guard 180 → 850), cyl2 intake at 170
    assert len(hits) >= 8
    for i, kind, arrive, event in hits:
        err = (arrive - event + 360) % 720 - 360
        assert abs(err) <= half_step, (i, kind, arrive, event)
        expected = tm[i].open_deg if kind == 'open' else tm[i].close_deg
        assert event == pytest.approx(expected)
    # alternation open/close per valve
    for i in range(2):
        kinds = [h[1] for h in hits if h[0] == i]
        assert kinds[0] == 'open' and all(a != b for a, b in zip(kinds, kinds[1:]))


def test_scheduler_never_opens_an_unlatched_valve_and_skips_late_openings():
    dt, rpm = 50e-6, 6000.0
    tm = build_valve_timing(['cyl1_exhaust_a'])
    s = EventScheduler(tm, TimingParams(max_late_deg=3.0))
    lead = np.array([1.5e-3])
    # never latched closed → the opening is missed once it is > 3° late, never started
    ev = _run(s, rpm, dt, int(2.5 * 720 / (6 * rpm * dt)), lead, lead,
              lambda k: np.array([False]), lambda k: np.array([False]))
    assert [e[1] for e in ev] == ['missed', 'missed']
    for e in ev:
        assert e[5] == 0.0
    assert s.missed_count[0] == 2


def test_scheduler_closes_late_rather_than_never():
    dt, rpm = 50e-6, 6000.0
    tm = build_valve_timing(['cyl1_exhaust_a'])
    s = EventScheduler(tm)
    lead = np.array([1.5e-3])
    steps_per_cycle = int(720 / (6 * rpm * dt))
    opened_at = {}

    def latched_open(k):  # latches open only 150 crank deg after its close start would have been
        return np.array(bool(opened_at) and k > opened_at['k'] + int(390 / (6 * rpm * dt)))

    def latched_closed(k):
        return np.array(not opened_at)
    out = []
    crank = 0.0
    for k in range(2 * steps_per_cycle):
        d = s.step(crank % 720, rpm, dt, lead, lead, latched_closed(k), latched_open(k))
        if d.start_open[0]:
            opened_at['k'] = k
        if d.start_close[0]:
            out.append(d.late_deg[0])
            break
        crank += 6 * rpm * dt
    assert len(out) == 1 and out[0] > 100.0
    assert s.late_close_count[0] == 1


def test_scheduler_no_plan_means_no_opening():
    dt, rpm = 50e-6, 3000.0
    s = EventScheduler(build_valve_timing(['cyl1_intake_a']))
    nan = np.array([np.nan])
    ev = _run(s, rpm, dt, int(1.5 * 720 / (6 * rpm * dt)), nan, nan,
              lambda k: np.array([True]), lambda k: np.array([False]))
    assert ev and all(e[1] == 'missed' for e in ev)


def test_unwrap_handles_wrap_and_backward_noise():
    s = EventScheduler(build_valve_timing(['cyl1_intake_a']))
    assert s.update_crank(719.0) == 719.0
    assert s.update_crank(1.0) == pytest.approx(721.0)
    assert s.update_crank(0.5) == pytest.approx(721.0)      # backwards noise ignored
    assert s.update_crank(10.0) == pytest.approx(730.0)
