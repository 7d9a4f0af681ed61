"""Analysis of a synthetic plant trace with known answers."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ctamd_bringup.analysis import Event, Run, match_events, recompute_events, summary
from ctamd_model import SuiteParams

DT = 50e-6


def _cubic(n, full):
    s = np.linspace(0, 1, n)
    return full * (3 * s ** 2 - 2 * s ** 3)


def _run(rpm=6000.0):
    """One valve: seated, opens in 4.5 ms with −10 A, dwells, closes, dwells."""
    p = SuiteParams()
    full = p.actuator.full_lift
    n_tr, n_dwell = 91, 200
    lift = np.concatenate([np.zeros(n_dwell), _cubic(n_tr, full), np.full(n_dwell, full),
                           _cubic(n_tr, full)[::-1], np.zeros(n_dwell)])
    n = lift.size
    t = np.arange(n) * DT
    moving = np.zeros(n, bool)
    moving[n_dwell:n_dwell + n_tr - 1] = True
    moving[2 * n_dwell + n_tr:2 * n_dwell + 2 * n_tr - 1] = True
    current = np.where(moving, -10.0, 0.0)
    # The coil is energised 10 steps before each departure (current build-up).
    current[n_dwell - 10:n_dwell] = -10.0
    current[2 * n_dwell + n_tr - 10:2 * n_dwell + n_tr] = -10.0
    seated = (lift <= 0) & ~moving
    at_stop = (lift >= full) & ~moving
    impact = np.full(n, np.nan)
    impact[n_dwell + n_tr - 1:] = 0.12
    impact[2 * n_dwell + 2 * n_tr - 1:] = 0.21
    col = lambda a: a[:, None]  # noqa: E731
    return Run(Path('synthetic'), p, ['cyl1_intake_a'], t, col(lift), col(current), col(np.full(n, 2.0)),
               col(seated), col(at_stop), col(impact), col(np.zeros(n)), t, np.full(n, rpm),
               np.mod(t * rpm * 6, 720), [], [], {})


def test_recomputed_events_have_the_known_metrics():
    run = _run()
    ev = recompute_events(run)
    assert [e.direction for e in ev] == ['open', 'close']
    full_t = 90 * DT
    # 5 % and 95 % of a cubic 3s²−2s³ are at s = 0.1353 and 0.8647.
    for e in ev:
        assert e.t_5_95 == pytest.approx(0.7294 * full_t, abs=DT)
        assert e.speed_rpm == 6000 and e.t_5_95_limit == pytest.approx(3.5e-3)
    assert ev[0].landing_velocity == 0.12 and ev[1].landing_velocity == 0.21
    R = run.params.actuator.R
    # 10 pre-drive steps + 90 moving steps at 10 A, for each transition.
    for e in ev:
        assert e.ohmic_loss == pytest.approx(R * 100 * 100 * DT, rel=1e-9)
        assert e.supply_energy == pytest.approx(-2.0 * 10 * 100 * DT, rel=1e-9)
    assert all(e.ok for e in ev)


def test_summary_energy_per_cycle_and_power():
    run = _run()
    ev = recompute_events(run)
    (row,) = summary(ev, n_valves=16)
    e_cycle = ev[0].ohmic_loss + ev[1].ohmic_loss
    assert row['energy_per_valve_cycle_mJ'] == pytest.approx(1e3 * e_cycle)
    assert row['power_per_valve_W'] == pytest.approx(e_cycle / 0.02)     # 6000 rpm: 20 ms per cycle
    assert row['power_engine_W'] == pytest.approx(16 * e_cycle / 0.02)
    assert row['passed'] == 2


def test_limits_fail_when_exceeded_and_reports_match():
    ev = recompute_events(_run(rpm=9000.0))       # 2.33 ms allowed: the 3.3 ms cubic fails
    assert not any(e.t_ok for e in ev)
    reported = [Event(e.valve, e.kind, e.direction, e.t_start + 1e-4, e.speed_rpm, e.t_5_95, e.t_5_95_limit,
                      e.landing_velocity, e.landing_limit, e.ohmic_loss, 0.0, 0.0, 0.0) for e in ev]
    pairs = match_events(reported, ev)
    assert len(pairs) == 2 and all(r.direction == m.direction for r, m in pairs)


def test_supply_energy_follows_the_drive_topology():
    """A single switch at +2 V in the −1 carried sense runs at d = (−2 + 24)/48: the bus gives
    d·24 V·10 A over the same 100 steps, nothing back (the driver's rule, ctamd_model's)."""
    import dataclasses

    from ctamd_model import DriveParams
    run = _run()
    run = dataclasses.replace(run, params=dataclasses.replace(run.params, drive=DriveParams(topology='single_switch')))
    for e in recompute_events(run):
        assert e.supply_energy == pytest.approx((22.0 / 48.0) * 24.0 * 10 * 100 * DT, rel=1e-9)


def _event(t, rpm, supply, ohmic=0.0):
    return Event('cyl1_intake_a', 'intake', 'open', t, rpm, 1e-3, 3.5e-3, 0.1, 0.3, ohmic, float('nan'), supply,
                 float('nan'))


def test_band_energy_sums_events_per_band_over_the_time_in_the_band():
    from ctamd_bringup.analysis import band_energy, band_of, energy_series
    # 10 s: 4 s at 800 rpm, 3 s at 3000, 3 s at 6000 (engine state every 0.5 s)
    engine_t = np.arange(0.0, 10.01, 0.5)
    speed = np.where(engine_t < 4.0, 800.0, np.where(engine_t < 7.0, 3000.0, 6000.0))
    events = [_event(1.0, 800.0, 0.1, 0.05), _event(2.0, 810.0, 0.1, 0.05), _event(5.0, 3000.0, 0.3, 0.1),
              _event(8.0, 6000.0, 0.5, 0.2), _event(9.0, 5990.0, 0.5, 0.2), _event(9.5, 1000.0, 0.7)]
    rows = {r['band'].split()[0]: r for r in band_energy(events, engine_t, speed)}
    assert [r['band'] for r in band_energy([], engine_t, speed)][:5] == [
        'idle <1000', 'low 1000-2500', 'mid 2500-4000', 'high 4000-5500', 'top >5500']
    assert rows['idle']['time_s'] == pytest.approx(4.0) and rows['idle']['events'] == 2
    assert rows['idle']['supply_energy_J'] == pytest.approx(0.2)
    assert rows['idle']['mean_power_W'] == pytest.approx(0.2 / 4.0)
    assert rows['idle']['mean_ohmic_power_W'] == pytest.approx(0.1 / 4.0)
    assert rows['low']['events'] == 1 and rows['low']['time_s'] == 0.0      # 1000 rpm is in [1000, 2500)
    assert np.isnan(rows['low']['mean_power_W'])
    assert rows['mid']['mean_power_W'] == pytest.approx(0.3 / 3.0)
    assert rows['top']['supply_energy_J'] == pytest.approx(1.0) and rows['top']['events'] == 2
    assert rows['total']['supply_energy_J'] == pytest.approx(2.2) and rows['total']['time_s'] == pytest.approx(10.0)
    assert rows['total']['mean_power_W'] == pytest.approx(0.22)
    assert list(band_of([999.9, 1000.0, 5500.0, float('nan')])) == [0, 1, 4, -1]
    t0, per_bin, cum, power = energy_series(events, 10.0, 2.0)
    assert list(t0) == [0, 2, 4, 6, 8] and per_bin == pytest.approx([0.1, 0.1, 0.3, 0.0, 1.7])
    assert cum[-1] == pytest.approx(2.2) and power == pytest.approx(per_bin / 2.0)


def test_a_windowed_trace_is_recomputed_window_by_window():
    """The synthetic run cut into windows: a transition whole inside one is found with the same
    metrics; one whose drive began before its window began is left out."""
    from ctamd_bringup.analysis import cross_check, full_rate_segments
    run = _run()
    full = recompute_events(run)
    n = len(run.t)
    # window 1: the opening (drive from step 190) and its dwell; a gap; window 2 starts after the
    # closing's drive began (step 481), so it holds no whole transition; decimated samples between.
    keep = np.zeros(n, bool)
    keep[150:470] = True
    keep[485:] = True
    keep[::40] = True
    idx = np.nonzero(keep)[0]
    cut = dataclasses.replace(run, t=run.t[idx], lift=run.lift[idx], current=run.current[idx],
                              voltage=run.voltage[idx], seated=run.seated[idx], at_stop=run.at_stop[idx],
                              impact_v=run.impact_v[idx], impacts=run.impacts[idx])
    segs = full_rate_segments(cut.t)
    assert segs == [slice(4, 324), slice(325, 622)]      # the two windows (single decimated samples are no window)
    ev = recompute_events(cut)
    assert [e.direction for e in ev] == ['open']
    assert ev[0].ohmic_loss == pytest.approx(full[0].ohmic_loss, rel=1e-9)
    assert ev[0].t_5_95 == full[0].t_5_95 and ev[0].supply_energy == pytest.approx(full[0].supply_energy)
    check = cross_check(match_events(full, ev))
    assert check['pairs'] == 1 and check['ohmic_loss_J'] == pytest.approx(0.0, abs=1e-12)


def test_a_run_cut_at_the_trace_end_and_two_runs_compared_per_band():
    from ctamd_bringup.analysis import band_energy
    from ctamd_bringup.analyze import compare_bands, cut_run
    run = dataclasses.replace(_run(), reported=[_event(0.01, 6000.0, 1.0), _event(0.03, 6000.0, 2.0)])
    cut = cut_run(run, 0.02)
    assert cut.t[-1] <= 0.02 and cut.engine_t[-1] <= 0.02 and len(cut.lift) == len(cut.t)
    assert [e.t_start for e in cut.reported] == [0.01]
    a = band_energy(run.reported, [0.0, 1.0], [6000.0, 6000.0])
    b = band_energy([_event(0.01, 6000.0, 4.0)], [0.0, 1.0], [6000.0, 6000.0])
    rows = {r['band']: r for r in compare_bands(a, b)}
    assert rows['total']['energy_a_J'] == 3.0 and rows['total']['energy_b_J'] == 4.0
    assert rows['top >5500']['a_over_b'] == pytest.approx(0.75) and rows['top >5500']['power_b_W'] == 4.0
    assert np.isnan(rows['idle <1000']['a_over_b'])
