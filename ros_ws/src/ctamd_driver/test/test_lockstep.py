"""LockStepClient: what the driver does with each ActuatorState (no ROS, no process)."""
import random

import pytest

from ctamd_driver.lockstep import Action, LockStepClient, LoopTimer

NAMES = ['cyl1_intake_a', 'cyl1_exhaust_a']
SIZES = (2, 2, 2, 2, 2)


def _subs(n):
    calls = []

    def count():
        calls.append(1)
        return n
    count.calls = calls
    return count


def test_valves_come_from_the_first_state_that_names_any():
    c = LockStepClient()
    assert c.on_state(0, [], (), _subs(1)) is Action.IGNORE
    assert c.valve_names is None and c.stats['rejected_states'] == 1
    assert c.on_state(0, NAMES, SIZES, _subs(1)) is Action.STEP
    assert c.valve_names == NAMES and c.last_step == 0


def test_waits_for_the_subscribers_before_the_first_answer_only():
    c = LockStepClient(NAMES, wait_for_subscribers=2)
    assert c.on_state(0, NAMES, SIZES, _subs(1)) is Action.WAIT
    assert c.last_step is None
    subs = _subs(2)
    assert c.on_state(0, NAMES, SIZES, subs) is Action.STEP
    c.answered('cmd0')
    fewer = _subs(0)                                  # a recorder leaving later does not stop the loop
    assert c.on_state(1, NAMES, SIZES, fewer) is Action.STEP
    assert len(subs.calls) == 1 and not fewer.calls


def test_resend_duplicate_old_and_gap():
    c = LockStepClient(NAMES, wait_for_subscribers=0)
    assert c.on_state(5, NAMES, SIZES, _subs(0)) is Action.STEP
    assert c.on_state(5, NAMES, SIZES, _subs(0)) is Action.IGNORE     # nothing answered yet to re-send
    c.answered('cmd5')
    assert c.on_state(5, NAMES, SIZES, _subs(0)) is Action.RESEND and c.last_command == 'cmd5'
    assert c.on_state(4, NAMES, SIZES, _subs(0)) is Action.IGNORE
    assert c.on_state(6, NAMES, SIZES, _subs(0)) is Action.STEP
    assert c.on_state(9, NAMES, SIZES, _subs(0)) is Action.STEP
    assert c.stats == dict(commands_published=0, states=6, rejected_states=0, step_gaps=1, duplicate_states=1,
                           old_states=2, commands=1, implausible_steps=0, resyncs=0)
    assert c.stale_step == 9


@pytest.mark.parametrize('names, sizes', [(NAMES[::-1], SIZES), (NAMES[:1], SIZES), (NAMES, (2, 2, 1, 2, 2)),
                                          ([], ())])
def test_mismatched_states_are_rejected_and_answered(names, sizes):
    c = LockStepClient(NAMES, wait_for_subscribers=0)
    assert c.on_state(0, names, sizes, _subs(0)) is Action.REJECT
    c.answered('zeros')
    assert c.stats['rejected_states'] == 1 and c.stats['commands'] == 1 and c.last_step is None
    assert c.on_state(0, NAMES, SIZES, _subs(0)) is Action.STEP     # the good state k is still answered


def test_a_sim_that_resends_every_state_it_waits_on():
    """Against a sim re-sending state k until command k arrives (some answers slow): every step answered
    once, in order, no gaps, and commands = states - duplicates - old (what the node test checks)."""
    rnd = random.Random(4)
    c = LockStepClient(NAMES, wait_for_subscribers=1)
    answered = []
    k, sent = 0, 0
    while k < 200:
        act = c.on_state(k, NAMES, SIZES, _subs(1 if sent > 3 else 0))
        sent += 1
        if act is Action.STEP:
            c.answered(f'cmd{k}')
            answered.append(k)
        elif act is Action.RESEND:
            assert c.last_command == f'cmd{k}'
        if act in (Action.STEP, Action.RESEND) and rnd.random() < 0.8:
            k += 1                                     # the command got through: next state
    st = c.stats
    assert answered == list(range(200)) and st['step_gaps'] == 0 and st['old_states'] == 0
    assert st['commands'] == st['states'] - st['duplicate_states'] - st['old_states'] - 4   # 4 waited


def test_loop_timer_figures_per_period():
    t = LoopTimer(10.0)
    for s in (1e-3, 3e-3):
        t.add(s)
    assert t.period(12.0) == {'loop_rate_hz': '1.0', 'max_callback_ms': '3.000', 'mean_callback_ms': '2.000'}
    assert t.period(13.0) == {'loop_rate_hz': '0.0', 'max_callback_ms': '0.000', 'mean_callback_ms': '0.000'}


# issue 12 item 13: one state with an absurd step must not wedge the client
def test_an_implausible_step_jump_is_ignored_and_the_real_steps_go_on():
    c = LockStepClient(NAMES, wait_for_subscribers=0)
    for k in range(3):
        assert c.on_state(k, NAMES, SIZES, _subs(0)) is Action.STEP
        c.answered(f'cmd{k}')
    assert c.on_state(2 ** 63, NAMES, SIZES, _subs(0)) is Action.IGNORE
    assert c.last_step == 2 and c.stats['implausible_steps'] == 1
    assert c.on_state(3, NAMES, SIZES, _subs(0)) is Action.STEP


def test_a_bogus_first_step_is_left_behind_once_the_real_sim_repeats_its_state():
    """A bogus first state (adopted: nothing to compare it with) is followed by the real sim's state k,
    re-sent because nobody answers it: after ``resync_states`` consistent states the client follows them."""
    c = LockStepClient(NAMES, wait_for_subscribers=0)
    assert c.on_state(2 ** 63, NAMES, SIZES, _subs(0)) is Action.STEP
    c.answered('bogus')
    acts = [c.on_state(7, NAMES, SIZES, _subs(0)) for _ in range(c.resync_states)]
    assert acts[:-1] == [Action.IGNORE] * (c.resync_states - 1) and acts[-1] is Action.STEP
    assert c.last_step == 7 and c.stats['resyncs'] == 1
    c.answered('cmd7')
    assert c.on_state(8, NAMES, SIZES, _subs(0)) is Action.STEP


def test_scattered_bad_steps_never_resynchronise():
    """Resynchronising needs consecutive, mutually consistent states: interleaved junk does not move it."""
    c = LockStepClient(NAMES, wait_for_subscribers=0)
    rnd = random.Random(1)
    for k in range(100):
        assert c.on_state(k, NAMES, SIZES, _subs(0)) is Action.STEP
        c.answered(f'cmd{k}')
        assert c.on_state(rnd.choice([2 ** 63, 2 ** 40, k + 10 ** 7]), NAMES, SIZES, _subs(0)) is Action.IGNORE
    assert c.last_step == 99 and c.stats['resyncs'] == 0
