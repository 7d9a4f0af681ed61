"""The runs behind the golden file: planner results and a 16-valve closed loop, in-process.

Issue 9 is a redesign with unchanged behaviour.  ``record.py`` ran these on the
code before the redesign and wrote ``golden.json``; ``test_golden.py`` runs them
again and compares.  Only public entry points of the planner, sim and driver
are used, so a refactor keeps these calls (update a call, never a number).
"""
from __future__ import annotations

import numpy as np

PLANNER_CASES = [(6000.0, 'open'), (3000.0, 'open'), (6000.0, 'close'), (3000.0, 'close')]
NM_BUDGET = 30000
CLOSED_LOOP_RPM = 6000.0
CLOSED_LOOP_CYCLES = 2
EVENT_FIELDS = ('valve_name', 'valve_kind', 'direction', 'engine_cycle', 'crank_angle_start_deg', 't_start',
                't_end', 't_5_95', 'landing_velocity', 'ohmic_loss', 'planned_ohmic_loss', 'supply_energy',
                'max_tracking_error', 'rms_tracking_error', 'completed')


def planner_results() -> dict:
    """Nelder–Mead and the reference optimum at 6000 and 3000 rpm, both directions."""
    from ctamd_model import SuiteParams
    from ctamd_planner.optimiser import nelder_mead
    from ctamd_planner.phase_plane import PhaseGrid, Problem
    from ctamd_planner.plan import plan_from_profile
    from ctamd_planner.reference import reference_optimum
    suite = SuiteParams()
    out = {}
    for rpm, direction in PLANNER_CASES:
        g = PhaseGrid(Problem(suite, rpm, direction))
        nm = nelder_mead(g, max_evaluations=NM_BUDGET)
        m = plan_from_profile('nelder_mead', g, nm.profile).metrics()
        ref = reference_optimum(g, starts=[nm.current])
        out[f'{int(rpm)}_{direction}'] = {
            'nm_ohmic_loss': float(nm.profile.loss), 'nm_evaluations': int(nm.evaluations),
            'nm_feasible': bool(nm.profile.feasible), 'nm_t_5_95': m['t_5_95'],
            'nm_landing_velocity': m['landing_velocity'], 'nm_supply_energy': m['supply_energy'],
            'ref_ohmic_loss': float(ref.profile.loss), 'ref_converged': bool(ref.success),
        }
    return out


def closed_loop_events(plans) -> list[dict]:
    """Per-event metrics of all 16 valves over CLOSED_LOOP_CYCLES cycles at 6000 rpm (nominal sensors)."""
    from ctamd_driver.driver_core import DriverConfig, DriverCore
    from ctamd_sim.engine_sim import EngineSim
    sim = EngineSim({'sensors.encoder_bits': 14, 'sensors.current_noise': 0.1,
                     'sensors.measure_velocity': False, 'crank.initial_speed_rpm': CLOSED_LOOP_RPM})
    core = DriverCore(sim.valve_names, sim.suite, DriverConfig())
    for p in plans:
        core.add_plan(p)
    steps = int(round(CLOSED_LOOP_CYCLES * 720.0 / (6.0 * CLOSED_LOOP_RPM) / sim.dt))
    m = sim.measurement
    events = []
    for _ in range(steps):
        m = sim.step(core.step(m))
        events += core.pop_events()
    return [{f: _plain(getattr(e, f)) for f in EVENT_FIELDS} for e in events]


def _plain(v):
    return v if isinstance(v, (str, bool)) else float(v)


def plans_6000(suite=None):
    """The driver's 6000 rpm plans (open and close, intake = exhaust), from Nelder–Mead."""
    import dataclasses

    from ctamd_driver.plans import Plan
    from ctamd_model import SuiteParams
    from ctamd_planner.optimiser import nelder_mead
    from ctamd_planner.phase_plane import PhaseGrid, Problem
    from ctamd_planner.plan import plan_from_profile
    suite = suite or SuiteParams()
    out = []
    for direction in ('open', 'close'):
        g = PhaseGrid(Problem(suite, CLOSED_LOOP_RPM, direction))
        nm = nelder_mead(g, max_evaluations=20000)
        pl = plan_from_profile('nelder_mead', g, nm.profile, evaluations=nm.evaluations)
        s = pl.sample(20000.0)
        base = Plan.from_arrays('intake', direction, CLOSED_LOOP_RPM,
                                *(np.asarray(s[k]) for k in ('time', 'theta_m', 'omega_m', 'alpha_m', 'lift',
                                                             'current', 'voltage')),
                                method='nelder_mead', topology=suite.drive.topology,
                                params_digest=suite.digest(), ohmic_loss=pl.metrics()['ohmic_loss'])
        out += [base, dataclasses.replace(base, valve_kind='exhaust')]
    return out


BAG_PROFILE = '1500:0.09,3000:0.06,6000:0.09'
BAG_PROFILE_END = 0.24          # s of simulated time
BAG_TOPICS = ('/actuator/state', '/actuator/command', '/engine/state', '/valve_events', '/controller_state')
BAG_LAST_STEP = 4700            # 5 ms before BAG_PROFILE_END at 20 kHz: clear of the stop at the end
BAG_EVENTS_END = 0.09           # s: valve events are compared over the first hold only (see bag_counts)


def bag_counts(bag) -> dict:
    """Distinct messages per lock-step topic up to the profile's end, by the messages' own stamps.

    After the profile ends the supervisor stops the nodes in wall time, and the
    sim re-sends a state that waits for its command, so raw counts and receive
    times depend on the machine; distinct stamps (or steps) up to the end come
    from the lock-step run alone and are deterministic.  Left out: topics stamped by wall timers (/diagnostics,
    /planned_trajectory), /joint_states (best effort by design: a viewer's topic
    may drop) and /engine/command, whose sim-time timer in the speed profile
    skips ticks when /clock outruns a loaded host.  /valve_events are counted
    over the first hold only: the later speed steps reach the sim at a step that
    depends on DDS latency against the lock-step (168 or 172 events by 0.235 s
    in two runs of one commit), so what follows them is not reproducible to the
    event (step-indexed speed commands, issue 11, would make it so).
    """
    from rosbags.highlevel import AnyReader
    end_ns = int(round(BAG_LAST_STEP * 50e3))
    seen = {}
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic in BAG_TOPICS]
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            if hasattr(m, 'step'):
                if m.step > BAG_LAST_STEP:
                    continue
                key = ('step', int(m.step))
            else:
                key = m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
                if key > (int(round(BAG_EVENTS_END * 1e9)) if c.topic == '/valve_events' else end_ns):
                    continue
            seen.setdefault(c.topic, set()).add((key, getattr(m, 'valve_name', None), getattr(m, 'direction', None)))
    return {k: len(v) for k, v in sorted(seen.items())}


def record_bag(run_dir, engine_yaml):
    from ctamd_bringup.engine import run_once
    outcome, bag = run_once(run_dir, profile=BAG_PROFILE, method='nelder_mead', topology=None,
                            params=engine_yaml, timeout=900, echo=lambda *a: None)
    assert outcome == 'done', outcome
    return bag
