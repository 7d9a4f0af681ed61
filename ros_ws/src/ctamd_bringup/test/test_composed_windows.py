"""Windows where the messages are made: the composed engine keeps the actuator topics' steps at full
rate only in the windows (every Nth valve event, fixed ones), decimated elsewhere, by the recorder's
own rule, while the quiet steps run in the compiled loop; a recorder given the same windows keeps
every message it is sent (plain pytest, no DDS)."""
import dataclasses

import numpy as np
import pytest

pytest.importorskip('ctamd_interfaces.msg')
pytest.importorskip('ctamd_planner.optimiser')

from ctamd_bringup.composed import ComposedEngine, Every  # noqa: E402
from ctamd_bringup.composed_loop import VALVE_FIELDS  # noqa: E402
from ctamd_bringup.recording import WindowConfig, WindowedTopics  # noqa: E402

from test_composed import make_pair, plans  # noqa: E402,F401 (the fixture)

STEPS = 1800
TOPIC = 'actuator/state'


def config():
    # 50 µs steps: windows of 0.2 ms either side of every 8th event, one message per 2 ms elsewhere,
    # decided 20 ms (400 steps) late, longer than a transition (the recorder, deciding message by message,
    # and the engine, slice by slice, then see the same windows, none truncated); a fixed one at 10-12 ms
    return WindowConfig(frozenset({TOPIC}), every_n_events=8, pre_s=2e-4, post_s=2e-4, fixed=((0.010, 0.012),),
                        decimate_period_s=2e-3, delay_s=20e-3)


def run(plans, every, windows, slices=(1, 7, 250), compiled=True, snapshots=None):
    core, sim = make_pair(plans)
    eng = ComposedEngine(core, sim, every, compiled=compiled, windows=windows)
    if snapshots is not None:        # each step's measurement and command as it is stepped (the sim reuses buffers)
        step = sim.step

        def snap(v):
            m = sim.measurement
            snapshots[m.step] = [np.array(v if f == 'command' else getattr(m, f), float) for f in VALVE_FIELDS]
            return step(v)
        sim.step = snap
    outs, rows, i = [], [], 0
    while eng.step_index < STEPS:
        n = min(slices[i % len(slices)], STEPS - eng.step_index)
        i += 1
        sl = eng.advance(n)
        outs += sl.steps
        rows += sl.rows
    rows += eng.flush_windows()
    steps = np.concatenate([r.steps for r in rows]) if rows else np.zeros(0, int)
    valves = np.concatenate([r.valves for r in rows]) if rows else np.zeros((0, len(VALVE_FIELDS), 0))
    return eng, outs, steps, valves


def test_full_rate_steps_only_in_windows_by_the_recorders_rule(plans):
    quiet = Every(actuator=1, engine=50, joints=0, controller=0, clock=100)
    # the reference: every step's actuator/state (step by step), then the recorder's windows over it
    snaps = {}
    ref_eng, ref_outs, _, _ = run(plans, quiet, None, compiled=False, snapshots=snaps)
    full = [r for r in ref_outs if r.actuator]
    assert [r.step for r in full] == list(range(STEPS))
    rec = WindowedTopics(config())
    kept = []
    for r in ref_outs:          # in the recorder's order: the step's events, then its actuator/state
        for e in r.events:
            rec.event(e.t_start, e.t_end)
        kept += [step for _, step, _ in rec.offer(TOPIC, r.step * ref_eng.dt_ns, r.step, bag_ns=r.step)]
    kept += [step for _, step, _ in rec.flush()]
    assert rec.stats.truncated == 0

    eng, outs, steps, valves = run(plans, quiet, WindowedTopics(config()))
    if eng.loop is None or not eng.loop.usable():
        pytest.skip('no compiled loop here (numba not installed)')
    assert eng.loop.compiled_steps > STEPS // 2            # the windows did not stop the compiled loop
    assert not any(r.actuator for r in outs)                # the actuator topics come only as windowed rows
    assert steps.tolist() == kept                           # the same steps as the recorder keeps of a full trace
    st = eng.windowed.windows.stats
    assert st.truncated == 0 and st.windows >= 3 and st.in_window > st.decimated > 0 and st.dropped > STEPS // 2
    # each row is its step's measurement and the command answering it (the step-by-step run's, to rounding)
    for j, k in enumerate(steps.tolist()):
        for f, name in enumerate(VALVE_FIELDS):
            np.testing.assert_allclose(valves[j, f], snaps[k][f], rtol=1e-9, atol=1e-9, equal_nan=True,
                                       err_msg=f'{name} at step {k}')
    # the same events as without windows
    got = [e for r in outs for e in r.events]
    ref = [e for r in ref_outs for e in r.events]
    assert [(e.valve_name, e.direction) for e in got] == [(e.valve_name, e.direction) for e in ref]
    assert all(a.ohmic_loss == pytest.approx(b.ohmic_loss, rel=1e-9) for a, b in zip(got, ref))

    # a recorder given the same windows keeps every message it is sent, none twice
    again = WindowedTopics(config())
    events = sorted((e.t_end, e.t_start) for e in got)
    kept2, i = [], 0
    for k in steps.tolist():
        while i < len(events) and events[i][0] <= k * eng.dt_ns * 1e-9:
            again.event(events[i][1], events[i][0])
            i += 1
        kept2 += [s for _, _, s in again.offer(TOPIC, k * eng.dt_ns, k)]
    for t_end, t_start in events[i:]:
        again.event(t_start, t_end)
    kept2 += [s for _, _, s in again.flush()]
    assert kept2 == steps.tolist() and again.stats.dropped == 0


def test_step_by_step_windowed_equals_compiled_windowed(plans):
    """Without the compiled loop the windowed rows come from the plain steps: the same steps, values."""
    quiet = Every(actuator=1, engine=50, joints=0, controller=0, clock=100)
    a = run(plans, quiet, WindowedTopics(config()), compiled=False)
    b = run(plans, quiet, WindowedTopics(config()))
    assert a[2].tolist() == b[2].tolist() and len(a[2]) > 0
    np.testing.assert_allclose(a[3], b[3], rtol=1e-9, atol=1e-9, equal_nan=True)
    assert dataclasses.asdict(a[0].windowed.windows.stats) == dataclasses.asdict(b[0].windowed.windows.stats)
