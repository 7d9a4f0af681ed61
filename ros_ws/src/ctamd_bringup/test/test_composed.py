"""ComposedEngine against the lock-step pair's computation, step by step (plain pytest, no DDS).

The reference loop is what the separate sim and driver nodes compute over topics: every state
goes through the sim's ActuatorState/EngineState messages, serialised and read back, and the
driver's conversions, every answer through an ActuatorCommand, in the lock-step order (engine/state k, actuator/state k,
the command answering k, then k -> k+1).  The composed engine must give the same voltages at
every step and the same per-event metrics, bit for bit.
"""
import dataclasses

import numpy as np
import pytest

pytest.importorskip('ctamd_interfaces.msg')
pytest.importorskip('ctamd_planner.optimiser')

from ctamd_driver.driver_core import DriverConfig, DriverCore  # noqa: E402
from ctamd_driver.plans import Plan  # noqa: E402
from ctamd_sim import EngineSim  # noqa: E402
from ctamd_testing import plans as plan_fixtures  # noqa: E402

from ctamd_bringup.composed import ComposedEngine, Every  # noqa: E402

RPM = 6000.0
NAMES = ['cyl1_intake_a', 'cyl1_exhaust_a', 'cyl3_intake_b', 'cyl4_exhaust_b']
STEPS = 900          # > 2 engine cycles at 6000 rpm: every valve opens and closes


@pytest.fixture(scope='module')
def plans():
    from ctamd_model import SuiteParams
    out = []
    for d in ('open', 'close'):
        base = Plan.from_arrays(**plan_fixtures.solved_plan(SuiteParams(), RPM, d, 'intake',
                                                            cache_dir=plan_fixtures.plans_dir()))
        out += [base, dataclasses.replace(base, valve_kind='exhaust')]
    return out


def make_pair(plans):
    sim = EngineSim({'valves.names': NAMES, 'crank.initial_speed_rpm': RPM, 'sensors.current_noise': 0.1,
                     'sensors.encoder_bits': 14, 'sensors.measure_velocity': False})
    core = DriverCore(sim.valve_names, sim.suite, DriverConfig(dt=sim.dt))
    for p in plans:
        core.add_plan(p)
    return core, sim


def lockstep_reference(plans, steps, engine_every=1):
    """The separate nodes' computation, through their message conversions and the wire: each message
    is serialised and read back, as DDS hands it to the other node (a preallocated message the sender
    refills in place must not reach the receiver's state as the same buffer)."""
    from rclpy.serialization import deserialize_message, serialize_message

    from ctamd_driver import convert as drv
    from ctamd_driver.driver_core import EngineInput
    from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, EngineState
    from ctamd_sim import convert as simc

    def wire(msg, kind):
        return deserialize_message(serialize_message(msg), kind)
    no_engine = EngineInput(0.0, 0.0, 0, None)        # the driver node's NO_ENGINE
    core, sim = make_pair(plans)
    dt_ns = int(round(sim.dt * 1e9))
    msgs = simc.StateMessages(sim.valve_names, dt_ns, sim.params)
    names = list(sim.valve_names)
    m, engine, volts, events = sim.measurement, None, [], []
    for _ in range(steps):
        if m.step % engine_every == 0:                         # the sim: engine/state first, then the state
            engine = drv.engine_input(wire(msgs.engine_state(m), EngineState)) or engine
        st = wire(msgs.actuator_state(m, False), ActuatorState)
        v = core.step(drv.measurement(st, core.n), engine or no_engine)      # the driver's callback
        cmd = wire(drv.command(st.step, names, v, st.header), ActuatorCommand)
        volts.append(np.array(cmd.voltage))
        events += core.pop_events()
        m = sim.step(simc.command_voltage(cmd.voltage))        # the sim's command callback
    return volts, events, sim


def composed_run(plans, steps, every, slices=(1, 7, 250), compiled=True):
    core, sim = make_pair(plans)
    eng = ComposedEngine(core, sim, every, compiled=compiled)
    volts, events, outs, i = [], [], [], 0
    while eng.step_index < steps:                      # uneven slices: a slice boundary changes nothing
        n = min(slices[i % len(slices)], steps - eng.step_index)
        i += 1
        sl = eng.advance(n)
        outs += sl.steps
        for rec in sl.steps:
            events += rec.events
            if rec.actuator:
                volts.append(np.array(rec.voltage))
    return volts, events, outs, eng


@pytest.mark.parametrize('engine_every', [1, 5])
def test_composed_engine_computes_what_the_lock_step_pair_computes(plans, engine_every):
    ref_v, ref_ev, ref_sim = lockstep_reference(plans, STEPS, engine_every)
    v, ev, _, eng = composed_run(plans, STEPS, Every(actuator=1, engine=engine_every))
    assert len(v) == len(ref_v) == STEPS
    assert all(np.array_equal(a, b) for a, b in zip(v, ref_v))          # every command, bit for bit
    assert len(ev) == len(ref_ev) >= 2 * len(NAMES)
    assert {(e.valve_name, e.direction) for e in ev} == {(n, d) for n in NAMES for d in ('open', 'close')}
    for a, b in zip(ev, ref_ev):
        assert dataclasses.asdict(a) == dataclasses.asdict(b)           # every per-event metric, exactly
    assert np.array_equal(eng.sim.energy.supply, ref_sim.energy.supply)
    assert eng.counters['events'] == len(ev)


def test_outputs_are_decimated_as_the_separate_nodes_publish(plans):
    every = Every(actuator=3, engine=2, joints=10, controller=20, clock=4)
    _, _, outs, eng = composed_run(plans, 200, every)
    steps = [r.step for r in outs]
    assert steps == sorted(set(steps)) and steps[0] == 0 and steps[-1] < 200
    for name, n in (('actuator', 3), ('engine', 2), ('joints', 10), ('clock', 4)):
        assert [r.step for r in outs if getattr(r, name)] == list(range(0, 200, n)), name
    cs = [r for r in outs if r.controller is not None]
    assert [r.step for r in cs] == list(range(0, 200, 20))
    assert all(r.controller['step'] == r.step for r in cs)
    assert all(r.measurement.step == r.step for r in outs)
    assert all((r.voltage is not None) == r.actuator for r in outs)
    assert eng.step_index == 200 and eng.counters['steps'] == 200


def test_the_driver_reads_the_header_stamp_time(plans):
    # k·dt_ns in whole nanoseconds, as the driver reads its header stamp: not the sim's k·dt
    core, sim = make_pair(plans)
    eng = ComposedEngine(core, sim)
    eng.advance(19)
    m = sim.measurement
    assert eng.seen(m).time == 950_000 * 1e-9 != m.time


def test_speed_commands_and_faults_are_checked_as_the_nodes_check_them(plans):
    core, sim = make_pair(plans)
    eng = ComposedEngine(core, sim)
    assert eng.command_speed(3000.0) == '' and sim.crank.speed_command_rpm == 3000.0
    assert eng.command_speed(float('nan')) and eng.counters['rejected_engine_commands'] == 1
    ok, msg = eng.set_fault('nope', 1)
    assert not ok and 'nope' in msg
    ok, msg = eng.set_fault(NAMES[0], 1)
    assert ok and sim.fault_codes[0] == 1
    assert not eng.waiting_for_plans(True, 'always')             # nothing asked yet
    core.set_speed_command(7000.0)                               # above the plans' 6000 rpm: a request
    assert core.plan_requests(0.0, True)
    assert eng.waiting_for_plans(True, 'always') and not eng.waiting_for_plans(False, 'always')
    assert not eng.waiting_for_plans(True, 'never')
    assert not eng.waiting_for_plans(True, 'uncovered')          # the crank's 6000 rpm is covered
    sim.crank.speed_rpm = 6500.0                                 # ... 6500 is not
    assert sim.engine_speed_rpm == 6500.0 and eng.waiting_for_plans(True, 'uncovered')
    with pytest.raises(ValueError):
        eng.waiting_for_plans(True, 'sometimes')


def test_driver_and_sim_must_drive_the_same_valves(plans):
    core, _ = make_pair(plans)
    with pytest.raises(ValueError, match='differ'):
        ComposedEngine(core, EngineSim({'valves.names': NAMES[:2]}))


def test_quiet_stretches_run_in_the_compiled_loop_with_the_same_events(plans):
    """Nothing published but engine/state every 50 steps and /clock every 100: the steps between run
    in the compiled loop, which stops after each finished transition, so every event comes with its
    own step; the per-event metrics are the step-by-step computation's (to 1e-9)."""
    every = Every(actuator=0, engine=50, joints=0, controller=0, clock=100)
    _, ref, ref_outs, ref_eng = composed_run(plans, STEPS, every, compiled=False)
    _, got, outs, eng = composed_run(plans, STEPS, every)
    if not eng.loop.usable():
        pytest.skip('no compiled loop here (numba not installed)')
    assert eng.loop.compiled_steps > STEPS // 2 and ref_eng.loop is None
    assert len(got) == len(ref) >= 2 * len(NAMES)
    for a, b in zip(got, ref):
        da, db = dataclasses.asdict(a), dataclasses.asdict(b)
        for f, x in da.items():
            y = db[f]
            if isinstance(x, float):
                assert x == pytest.approx(y, rel=1e-9, abs=1e-12, nan_ok=True), (a.valve_name, f)
            else:
                assert x == y, (a.valve_name, f)
    # each event published at the step it finished in, as step by step
    assert [(r.step, [e.valve_name for e in r.events]) for r in outs if r.events] == \
        [(r.step, [e.valve_name for e in r.events]) for r in ref_outs if r.events]
    assert [r.step for r in outs if r.engine] == list(range(0, STEPS, 50))
    assert [r.step for r in outs if r.clock] == list(range(0, STEPS, 100))
    assert eng.step_index == STEPS
