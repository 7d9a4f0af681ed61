"""LockStepServer: every branch of the sim's lock-step protocol, on fake time and a fake stepper."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ctamd_sim import EngineSim
from ctamd_sim.faults import FAULT_NONE, FAULT_STUCK
from ctamd_sim.lockstep import LockStepServer, Outputs

NAMES = ('v0', 'v1')


class FakeSim:
    """The part of EngineSim the server uses; |v| > 24 V or non-finite counts as one clamp."""

    def __init__(self, n=2, dt=5e-5):
        self.valve_names, self.n_valves, self.dt = NAMES[:n], n, dt
        self.step_index = 0
        self.counters = {'clamped_commands': 0}
        self.applied = []
        self.speed_command = None
        self.faults = {}

    @property
    def measurement(self):
        return SimpleNamespace(step=self.step_index)

    def step(self, v):
        v = np.asarray(v, dtype=float)
        self.counters['clamped_commands'] += int(np.sum(~np.isfinite(v) | (np.abs(v) > 24.0)))
        self.applied.append(v.copy())
        self.step_index += 1
        return self.measurement

    def set_speed_command(self, rpm):
        self.speed_command = rpm

    def set_fault(self, valve, code):
        if valve not in (None, *self.valve_names):
            raise KeyError(f'unknown valve {valve!r}')
        self.faults[valve] = code


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class Log:
    def __init__(self):
        self.warnings, self.infos = [], []

    def warning(self, text):
        self.warnings.append(text)

    def info(self, text):
        self.infos.append(text)


class Rig:
    """A server on a FakeSim, fake time and recording outputs."""

    def __init__(self, sim=None, subscribers=1, clock_out=False, **kw):
        self.sim = sim or FakeSim()
        self.clock, self.log = FakeClock(), Log()
        self.published = []               # (kind, step[, watchdog_tripped]) in publication order
        self.subscribers = subscribers
        out = Outputs(engine=lambda m: self.published.append(('engine', m.step)),
                      state=lambda m, wd: self.published.append(('state', m.step, wd)),
                      joints=lambda m: self.published.append(('joints', m.step)),
                      clock=(lambda k: self.published.append(('clock', k))) if clock_out else None)
        self.server = LockStepServer(self.sim, out, clock=self.clock, log=self.log,
                                     subscriber_count=lambda: self.subscribers, **kw)

    def states(self):
        return [p[1] for p in self.published if p[0] == 'state']

    def tick(self, dt):
        self.clock.t += dt
        self.server.on_timer()

    def answer(self, step=None, volts=(0.0, 0.0), names=()):
        k = self.sim.step_index if step is None else step
        return self.server.on_command(k, np.asarray(volts, dtype=float), names)


def test_start_publishes_state_zero_engine_first_and_each_command_steps_once():
    r = Rig(joint_states_every=2)
    r.server.start()
    assert r.published == [('engine', 0), ('state', 0, False), ('joints', 0)]
    assert r.answer(0, (1.0, -1.0)) == 'stepped'
    assert r.answer(1, (2.0, -2.0), names=list(NAMES)) == 'stepped'      # equal names are fine too
    assert r.sim.step_index == 2 and r.states() == [0, 1, 2]
    assert [v.tolist() for v in r.sim.applied] == [[1.0, -1.0], [2.0, -2.0]]
    assert ('joints', 1) not in r.published and ('joints', 2) in r.published
    assert r.server.counters['commands_accepted'] == 2 and r.server.counters['states_published'] == 3


def test_decimation_of_engine_state_and_joint_states_and_zero_means_never():
    r = Rig(engine_state_every=3, joint_states_every=0)
    r.server.start()
    for _ in range(6):
        r.answer()
    assert [p[1] for p in r.published if p[0] == 'engine'] == [0, 3, 6]
    assert not [p for p in r.published if p[0] == 'joints']


def test_the_answer_to_the_previous_step_is_a_duplicate_not_a_rejection():
    r = Rig()
    r.server.start()
    r.answer()
    assert r.answer(0) == 'duplicate'
    c = r.server.counters
    assert (c['duplicate_commands'], c['rejected_stale_step'], r.sim.step_index) == (1, 0, 1)
    assert not r.log.warnings


@pytest.mark.parametrize('step, volts, names, reason', [
    (5, (0.0, 0.0), (), 'rejected_stale_step'),               # a future step
    (-1, (0.0, 0.0), (), 'rejected_stale_step'),              # "the previous step" of step 0
    (0, (0.0,), (), 'rejected_bad_shape'),                    # one voltage for two valves
    (0, (0.0, 0.0), ('v1', 'v0'), 'rejected_bad_names'),      # other order
])
def test_bad_commands_are_rejected_counted_and_do_not_step(step, volts, names, reason):
    r = Rig()
    r.server.start()
    assert r.answer(step, volts, names) == reason
    assert r.server.counters[reason] == 1 and r.server.rejected_commands == 1
    assert r.sim.step_index == 0 and r.states() == [0]
    assert reason in r.log.warnings[0]


def test_a_stale_step_zero_at_step_zero_is_rejected_not_a_duplicate():
    r = Rig()
    r.server.start()
    r.answer()
    r.answer()
    assert r.answer(0) == 'rejected_stale_step'     # two behind: not the re-publish race
    assert 'step 0, expected 2' in r.log.warnings[0]


def test_rejection_warnings_are_throttled_per_kind_but_always_counted():
    r = Rig()
    r.server.start()
    for _ in range(3):
        r.answer(7)
    r.answer(0, (0.0,))
    assert r.server.rejected_commands == 4
    assert len(r.log.warnings) == 1                 # one warning per 2 s for every kind of rejection
    r.clock.t += 2.0
    r.answer(7)
    assert len(r.log.warnings) == 2
    r.answer(0, (float('nan'), 99.0))               # clamping has its own throttle
    assert len(r.log.warnings) == 3 and 'clamped 2' in r.log.warnings[-1]


def test_clamped_voltages_are_counted_and_the_step_still_advances():
    r = Rig()
    r.server.start()
    assert r.answer(0, (float('inf'), 1.0)) == 'stepped'
    assert r.server.counters['clamped_voltages'] == 1 and r.sim.step_index == 1
    assert r.log.warnings == ['clamped 1 NaN/inf/over-range voltage(s) at step 0 (clamped_voltages = 1)']


def test_wait_for_subscribers_holds_the_first_state_until_they_match():
    r = Rig(subscribers=0, wait_for_subscribers=2, republish_period=0.25)
    r.server.start()
    assert r.published == []
    r.subscribers = 1
    r.tick(1.0)
    assert r.published == []
    r.subscribers = 2
    r.tick(0.01)
    assert r.states() == [0] and r.server.counters['republished'] == 1
    r.answer()
    r.subscribers = 0                               # after the first command nobody is waited for
    r.tick(0.3)
    assert r.states() == [0, 1, 1]


def test_republish_only_after_the_period_since_the_last_publication():
    r = Rig(republish_period=0.25)
    assert r.server.timer_period == pytest.approx(0.05)     # min(0.25, 0.1, 1.0) / 2
    r.server.start()
    r.tick(0.2)
    assert r.states() == [0]
    r.tick(0.06)
    assert r.states() == [0, 0]
    r.answer()                                      # publishing step 1 restarts the period
    r.tick(0.2)
    assert r.states() == [0, 0, 1]
    r.tick(0.06)
    assert r.states() == [0, 0, 1, 1] and r.server.counters['republished'] == 2


def test_watchdog_holds_zero_volts_creeps_on_and_clears_on_a_valid_command():
    r = Rig(watchdog_timeout=0.5, watchdog_step_period=0.125, republish_period=10.0)   # exact binary times
    r.server.start()
    r.tick(5.0)                                     # no watchdog before the first command
    assert not r.server.watchdog_tripped
    r.answer(0, (3.0, 3.0))
    r.tick(0.5)
    assert not r.server.watchdog_tripped            # exactly the timeout: not yet
    r.tick(0.0625)
    assert r.server.watchdog_tripped and r.server.counters['watchdog_trips'] == 1
    assert r.sim.step_index == 2                    # the tripping tick already steps once
    assert 'holding 0 V' in r.log.warnings[-1]
    r.tick(0.0625)
    assert r.sim.step_index == 2                    # one step per watchdog_step_period
    r.tick(0.0625)
    assert r.sim.step_index == 3
    assert [v.tolist() for v in r.sim.applied[1:]] == [[0.0, 0.0]] * 2
    assert r.published[-1] == ('state', 3, True)
    assert r.answer(2) == 'duplicate'               # a late answer to the previous step clears nothing
    assert r.server.watchdog_tripped
    assert r.answer(3) == 'stepped'
    assert not r.server.watchdog_tripped and r.published[-1] == ('state', 4, False)
    assert r.log.infos[-1] == 'commands are back at step 3; watchdog cleared'
    assert r.server.counters['watchdog_trips'] == 1


def test_free_run_advances_per_tick_and_holds_the_last_command():
    sim = FakeSim(dt=5e-5)
    r = Rig(sim=sim, mode='free_run', free_run_tick=0.02, free_run_real_time_factor=0.01, subscribers=0,
            wait_for_subscribers=5)
    assert r.server.timer_period == 0.02 and r.server.free_steps == 4
    r.server.start()                                # free_run waits for nobody
    assert r.states() == [0]
    r.tick(0.02)
    assert r.states() == [0, 4]                     # only the last state of a tick is published
    assert r.answer(123456, (1.5, -2.0)) == 'held'  # any step index
    assert r.answer(1, (1.0,)) == 'rejected_bad_shape'
    r.tick(0.02)
    r.tick(0.02)
    assert r.states() == [0, 4, 8, 12]
    assert all(v.tolist() == [1.5, -2.0] for v in sim.applied[4:])


def test_free_run_counts_clamps_of_every_step_of_a_tick_and_trips_the_watchdog():
    r = Rig(mode='free_run', free_run_tick=0.02, free_run_real_time_factor=0.01, watchdog_timeout=0.5)
    r.server.start()
    r.answer(0, (99.0, 0.0))
    r.tick(0.02)
    assert r.server.counters['clamped_voltages'] == 4 and len(r.log.warnings) == 1
    r.tick(0.5)
    assert r.server.watchdog_tripped
    assert r.sim.applied[-1].tolist() == [0.0, 0.0]
    r.answer(0, (1.0, 1.0))
    assert not r.server.watchdog_tripped
    r.tick(0.02)
    assert r.sim.applied[-1].tolist() == [1.0, 1.0]


def test_engine_commands_must_be_finite_and_positive():
    r = Rig()
    assert not r.server.on_engine_command(float('nan'))
    assert not r.server.on_engine_command(-10.0)
    assert r.server.counters['rejected_engine_commands'] == 2 and len(r.log.warnings) == 1
    assert r.server.on_engine_command(4000.0) and r.sim.speed_command == 4000.0


def test_set_fault_reports_success_or_the_reason():
    r = Rig()
    assert r.server.set_fault('v1', FAULT_STUCK) == (True, 'stuck on v1')
    assert r.sim.faults == {'v1': FAULT_STUCK}
    assert r.server.set_fault('', FAULT_NONE) == (True, 'cleared faults of every valve')
    assert r.sim.faults[None] == FAULT_NONE
    ok, msg = r.server.set_fault('nope', FAULT_STUCK)
    assert not ok and 'unknown valve' in msg
    assert r.log.infos[0] == 'set_fault: stuck on v1 at step 0'


def test_step_rate_and_summary():
    r = Rig()
    r.server.start()
    for _ in range(10):
        r.answer()
    r.clock.t += 0.5
    assert r.server.step_rate() == pytest.approx(20.0)
    r.clock.t += 1.0
    assert r.server.step_rate() == 0.0
    line = r.server.summary()
    assert line.startswith('step 10 states_published=11 commands_accepted=10 duplicate_commands=0 ')
    assert line.endswith('watchdog_trips=0 republished=0')


def test_unknown_mode_is_refused():
    with pytest.raises(ValueError, match='free_run'):
        Rig(mode='fast')


def test_runs_engine_sim_itself():
    """The fake stands for EngineSim: the server drives the real one the same way."""
    sim = EngineSim({'valves': {'names': ['cyl1_intake_a', 'cyl1_exhaust_a']}})
    r = Rig(sim=sim)
    r.server.start()
    for k in range(3):
        assert r.answer(k, (0.5, float('nan'))) == 'stepped'
    assert sim.step_index == 3 and r.server.counters['clamped_voltages'] == 3
    assert r.server.set_fault('cyl1_exhaust_a', FAULT_STUCK) == (True, 'stuck on cyl1_exhaust_a')
    assert sim.fault_codes.tolist() == [0, FAULT_STUCK]
    assert r.server.set_fault('nope', FAULT_STUCK)[0] is False


def test_server_params_are_the_keyword_arguments_the_node_fills():
    import inspect
    from ctamd_sim.lockstep import SERVER_PARAMS
    kw = [p.name for p in inspect.signature(LockStepServer).parameters.values() if p.kind == p.KEYWORD_ONLY]
    assert set(SERVER_PARAMS) == set(kw) - {'subscriber_count', 'clock', 'log', 'clock_every'}


def test_clock_goes_out_every_clock_every_steps_between_engine_and_actuator_state():
    r = Rig(clock_out=True, clock_every=3)
    r.server.start()
    for _ in range(7):
        r.answer()
    assert [p[1] for p in r.published if p[0] == 'clock'] == [0, 3, 6]
    assert r.states() == list(range(8))             # the lock-step itself is every step
    i = r.published.index(('clock', 3))
    assert r.published[i - 1] == ('engine', 3) and r.published[i + 1] == ('state', 3, False)


def test_a_republished_state_repeats_its_clock_only_on_the_grid():
    r = Rig(clock_out=True, clock_every=2)
    r.server.start()
    r.answer()                                      # step 1: off the grid
    r.tick(r.server.republish_period + 1e-3)
    assert r.states() == [0, 1, 1] and [p for p in r.published if p[0] == 'clock'] == [('clock', 0)]
    with pytest.raises(ValueError, match='clock_every'):
        Rig(clock_every=0)


# issue 12 item 16: the sim validates speed commands with the driver's one rule
@pytest.mark.parametrize('rpm', [1e9, 1e308, float('inf'), 0.0, True, 'fast', None])
def test_engine_commands_beyond_the_speed_limit_are_rejected(rpm):
    r = Rig()
    assert not r.server.on_engine_command(rpm)
    assert r.server.counters['rejected_engine_commands'] == 1 and r.sim.speed_command is None


def test_sim_and_driver_accept_the_same_speed_commands():
    from ctamd_runtime.speed import MAX_SPEED_RPM
    driver = pytest.importorskip('ctamd_driver.driver_core')
    for rpm in (1.0, 6000.0, MAX_SPEED_RPM, MAX_SPEED_RPM * (1 + 1e-9), 1e9, 1e308, -1.0, float('nan')):
        core = driver.DriverCore(['cyl1_intake_a', 'cyl1_exhaust_a'])
        assert Rig().server.on_engine_command(rpm) == core.set_speed_command(rpm), rpm
