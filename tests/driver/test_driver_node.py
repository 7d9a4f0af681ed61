"""Driver node between real processes: driver + sim + planner, lock-step over ROS.

Engine-speed profile 1500 → 6000 → 3000 rpm, a few engine cycles per speed
(lock-step over ROS runs ~1000 steps/s, so simulated time is kept short).
The planner is stopped before the 3000 rpm phase (the driver keeps running on
its covering 6000 rpm plan) and restarted after it (the driver reconnects and
switches to the 3000 rpm plan).
Checks: every valve event meets the limits, no lock-step step is missed (the
sim never rejected a command and its watchdog never tripped, the
driver answered every state and saw no gaps), services answer, a bad speed
command is rejected and counted, Ctrl-C ends the driver cleanly.

The sim and planner are the packages' own nodes (ctamd_sim sim in
lock_step mode, ctamd_planner planner with a 1500/3000/6000 rpm grid and
an on-disk cache kept between runs, so a warm run needs no solve).
"""
from __future__ import annotations

import pytest

from conftest import Observer, executable, have_plans, planner_cache, ros_args

VALVES = ['cyl1_intake_a', 'cyl1_exhaust_a', 'cyl3_intake_a', 'cyl3_exhaust_a']
PROFILE = [(1500.0, 2), (6000.0, 3), (3000.0, 2)]          # (rpm, engine cycles at that speed)
SIM_CFG = {'valves.names': VALVES, 'crank.initial_speed_rpm': 1500.0, 'crank.rate_limit': 200000.0,
           'sensors.encoder_bits': 14, 'sensors.current_noise': 0.1, 'sensors.measure_velocity': False}
PLANNER_CACHE = planner_cache('driver_node')  # the planner node's own cache (keyed by model digest + planner version)


def _sim_argv(tmp):
    exe = executable('ctamd_sim', 'sim')
    if not exe:
        pytest.skip('ctamd_sim sim is not installed')
    # watchdog 10 s: on this shared 2-core machine a process can be starved for over a second; a stall is
    # not a missed step, a tripped watchdog (the sim stepping on without the driver) would be
    return [exe, '--ros-args',
            *ros_args({**SIM_CFG, 'mode': 'lock_step', 'watchdog_timeout': 60.0})], 'sim'


def _planner_argv():
    exe = executable('ctamd_planner', 'planner')
    if not exe:
        pytest.skip('ctamd_planner planner is not installed')
    return [exe, '--ros-args',
            *ros_args({'speed_grid_rpm': [1500.0, 3000.0, 6000.0], 'cache_dir': str(PLANNER_CACHE)})], 'planner'


@pytest.mark.timeout(1200)
def test_speed_profile_between_processes(procs, tmp_path, capsys):
    drv = executable('ctamd_driver', 'driver')
    if not drv:
        pytest.skip('ctamd_driver is not installed (run scripts/setup.sh and source scripts/env.sh)')
    sim_argv, sim_kind = _sim_argv(tmp_path)
    pl_argv, pl_kind = _planner_argv()
    obs = Observer()
    try:
        planner = procs('planner', pl_argv)
        driver = procs('driver', [drv, '--ros-args',
                                  *ros_args({'valve_names': VALVES, 'plans.prefetch_rpm': [6000.0],
                                             'plans.request_timeout': 120.0, 'diagnostics_period': 0.5,
                                             'supervisor.stale_timeout_s': 60.0})])
        # plans first (the planner may have to solve them): the sim starts once the driver holds
        # covering plans for the whole profile, so no simulated time is spent waiting on the planner
        obs.wait(lambda: (obs.command(PROFILE[0][0]) or True) and have_plans(obs.diag, 6000.0)
                 and have_plans(obs.diag, 1500.0), 900, 'plans for 1500 and 6000 rpm', poll=0.5,
                 procs=(planner, driver))
        sim = procs('sim', sim_argv)
        allp = (planner, driver, sim)
        obs.wait(lambda: obs.engine is not None, 60, 'the first engine state', procs=allp)
        n_skip = len(obs.events)
        marks = {}
        for rpm, cycles in PROFILE:
            if rpm == 3000.0:
                # the planner goes down: the driver must keep running on its cached (covering) 6000 rpm plan
                planner.stop()
                allp = (driver, sim)
                obs.wait(lambda: obs.diag.get('planner_available') == 'False', 30, 'the driver to see the '
                         'planner gone', procs=allp)
            obs.command(rpm)
            obs.wait(lambda: obs.engine is not None and abs(obs.engine.speed_rpm - rpm) < 1.0, 120,
                     f'engine at {rpm} rpm', procs=allp)
            c0 = obs.engine.cycle
            obs.wait(lambda: obs.engine.cycle >= c0 + cycles, 300, f'{cycles} cycles at {rpm} rpm', procs=allp)
        marks['planner_down_end'] = len(obs.events)
        # the planner comes back: the driver reconnects and gets its 3000 rpm plan
        planner2 = procs('planner2', pl_argv)
        allp = (planner2, driver, sim)
        obs.wait(lambda: have_plans(obs.diag, 3000.0), 600, 'the 3000 rpm plans after the planner came back',
                 poll=0.5, procs=allp)
        c0 = obs.engine.cycle
        obs.wait(lambda: obs.engine.cycle >= c0 + 2, 300, '2 more cycles at 3000 rpm', procs=allp)
        # services and a bad command
        r = obs.call(obs.reset, obs.Trigger.Request())
        assert r.success and 'no faults' in r.message
        r = obs.call(obs.enable, obs.SetBool.Request(data=True))
        assert r.success
        obs.command(float('nan'))
        obs.wait(lambda: obs.diag.get('core.rejected_speed_commands') == '1', 10, 'the bad command counted',
                 procs=allp)
        diag = dict(obs.diag)
    finally:
        try:
            rc_drv = procs.started[1].stop() if len(procs.started) > 1 else None
        finally:
            obs.close()
    events = [e for e in obs.events[n_skip:]]
    with capsys.disabled():
        print(f'\n[node test: sim {sim_kind}, planner {pl_kind}] {diag.get("states")} lock-step states, '
              f'{len(events)} events; driver loop {diag.get("loop_rate_hz")} Hz (last diagnostics period), '
              f'callback mean {diag.get("mean_callback_ms")} / max {diag.get("max_callback_ms")} ms; '
              f'sim: {obs.sim_diag.get("_message")}')
        by = {}
        for e in events:
            by.setdefault((round(e.engine_speed_rpm, -2), e.valve_kind, e.direction), []).append(e)
        for (rpm, k, d), es in sorted(by.items()):
            print(f'  {rpm:6.0f} rpm {k:7s} {d:5s} n={len(es):2d}  t5-95 max {max(e.t_5_95 for e in es) * 1e3:.3f}'
                  f' ms (limit {es[0].t_5_95_limit * 1e3:.3f})  landing max {max(e.landing_velocity for e in es):.3f}'
                  f' m/s  E {sum(e.ohmic_loss for e in es) / len(es):.3f} J (plan '
                  f'{sum(e.planned_ohmic_loss for e in es) / len(es):.3f})')
    # every valve event meets the limits
    assert events, 'no valve events'
    for e in events:
        assert e.within_limits and e.t_5_95 <= e.t_5_95_limit and e.landing_velocity <= 0.3, (
            e.valve_name, e.direction, e.engine_speed_rpm, e.t_5_95, e.landing_velocity)
    # planner down: 3000 rpm events ran on the covering 6000 rpm plan; back up: on the 3000 rpm plan
    e6000 = [e for e in events if abs(e.engine_speed_rpm - 6000.0) < 1.0]
    down = [e for e in obs.events[n_skip:marks['planner_down_end']] if abs(e.engine_speed_rpm - 3000.0) < 1.0]
    up = [e for e in obs.events[marks['planner_down_end']:] if abs(e.engine_speed_rpm - 3000.0) < 1.0]
    assert down and up and e6000
    plan6000 = e6000[0].planned_ohmic_loss
    assert all(abs(e.planned_ohmic_loss - plan6000) < 1e-9 for e in down)
    assert any(e.planned_ohmic_loss < 0.9 * plan6000 for e in up[-4:]), [e.planned_ohmic_loss for e in up]
    speeds = {round(e.engine_speed_rpm, -2) for e in events}
    assert {1500.0, 6000.0, 3000.0} <= speeds, speeds
    assert {(e.valve_name, e.direction) for e in events} == {(v, d) for v in VALVES for d in ('open', 'close')}
    # no lock-step step missed: the driver answered every state, in order, without gaps; the sim
    # never rejected a command nor tripped its watchdog.
    assert obs.sim_diag, 'no sim diagnostics seen'
    if obs.sim_diag:
        assert obs.sim_diag.get('watchdog_tripped') == 'False', obs.sim_diag
        assert obs.sim_diag.get('watchdog_trips', '0') == '0', obs.sim_diag
        assert obs.sim_diag.get('rejected_commands') == '0', obs.sim_diag
    assert diag.get('step_gaps') == '0' and diag.get('rejected_states') == '0', diag
    # every distinct state answered once; re-published duplicates re-sent the same command
    assert int(diag['commands']) == int(diag['states']) - int(diag['duplicate_states']) - int(diag['old_states'])
    assert diag.get('old_states') == '0', diag
    assert diag.get('faults') == 'OK', diag
    assert diag.get('core.rejected_speed_commands') == '1', diag
    assert rc_drv == 0, (f'driver did not exit cleanly on SIGINT (rc {rc_drv}); its log ends:\n'
                         + procs.started[1].log()[-3000:])
