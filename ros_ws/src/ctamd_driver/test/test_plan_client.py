"""PlanClient: asking the planner for plans, errors and backoff, the planner leaving and coming back
(no ROS, no process: the answers are built here)."""
import dataclasses

import pytest

from ctamd_driver.driver_core import DriverConfig, DriverCore
from ctamd_driver.plan_client import PlanAnswer, PlanClient, PlanRequest

from conftest import quintic_plan

NAMES = ['cyl1_intake_a', 'cyl1_exhaust_a']
KEYS = {(k, d) for k in ('intake', 'exhaust') for d in ('open', 'close')}


class Log:
    def __init__(self):
        self.lines = []

    def _add(self, level, text, **kw):
        self.lines.append((level, text))

    def info(self, text, **kw):
        self._add('info', text, **kw)

    def warning(self, text, **kw):
        self._add('warning', text, **kw)

    def error(self, text, **kw):
        self._add('error', text, **kw)

    def pop(self):
        out, self.lines = self.lines, []
        return out


def _client(**cfg):
    log = Log()
    c = PlanClient(log, method='nelder_mead', sample_rate_hz=20000.0, gas_force_peak=150.0, gas_force_decay=3e-4)
    c.attach(DriverCore(NAMES, config=DriverConfig(**{'plan_retry_min': 1.0, 'plan_retry_max': 4.0, **cfg})))
    return c, log


def _answer(req, **kw):
    p = quintic_plan(req.valve_kind, req.direction, req.engine_speed_rpm, **kw)
    fields = {f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.init and f.name in (
        'valve_kind', 'direction', 'engine_speed_rpm', 'time', 'theta_m', 'omega_m', 'alpha_m', 'lift', 'current',
        'voltage', 'method', 'topology', 'params_digest', 'ohmic_loss')}
    return PlanAnswer(True, 0, '', False, fields)


def test_requests_wait_for_the_valves_and_take_an_early_speed_command():
    log = Log()
    c = PlanClient(log)
    assert c.command_speed(3000.0) is True and c.tick(0.0, True) == []
    c.attach(DriverCore(NAMES))
    reqs = c.tick(0.0, True)
    assert c.core.speed_command == 3000.0
    # asked for at the speed + half the deadband (2 rpm at 3000 rpm): it covers 2999 .. 3001 rpm
    assert {(r.valve_kind, r.direction) for r in reqs} == KEYS and {r.engine_speed_rpm for r in reqs} == {3001.0}
    assert log.pop() == [('info', 'planner available')]
    assert c.stats['plan_requests'] == 4


def test_request_fields_gas_only_on_exhaust_opening():
    c, _ = _client()
    reqs = {(r.valve_kind, r.direction): r for r in c.tick(0.0, True)}
    assert reqs[('exhaust', 'open')] == PlanRequest('exhaust', 'open', 6000.0, 'nelder_mead', 20000.0, 150.0, 3e-4)
    assert reqs[('intake', 'open')].gas_force_peak == 0.0 and reqs[('exhaust', 'close')].gas_force_decay == 0.0
    assert c.tick(0.05, True) == []                               # in flight: not asked twice


def test_accepted_plans_reach_the_store():
    c, log = _client()
    reqs = c.tick(0.0, True)
    log.pop()
    for r in reqs:
        assert c.answered(r, _answer(r), 1.0) is not None
    assert c.stats == dict(plan_requests=4, plans_accepted=4, plan_errors=0, plans_provisional=0,
                           provisional_rerequests=0, provisional_held=0)
    assert all(c.core.store.can_open(k, 6000.0) for k in ('intake', 'exhaust'))
    lines = log.pop()
    assert len(lines) == 4 and all(lv == 'info' and 'accepted: 5-95' in t for lv, t in lines)
    assert c.tick(2.0, True) == []                                # nothing more wanted


@pytest.mark.parametrize('bad, message', [
    (lambda r: PlanAnswer(False, 2, 'infeasible: landing'), 'with code 2: infeasible: landing'),
    (lambda r: PlanAnswer(False), 'with code None'),
    (lambda r: _answer(dataclasses.replace(r, direction='close' if r.direction == 'open' else 'open')),
     'rejected: asked for'),
    (lambda r: _answer(r, T=12e-3), 'rejected: 5-95 % time'),     # too slow for 6000 rpm
    ('raise', 'failed: planner crashed'),
])
def test_errors_are_counted_logged_and_backed_off(bad, message):
    c, log = _client()
    c.command_speed(6000.0)             # the commanded speed is asked for until it is there (a prefetch once)
    reqs = c.tick(0.0, True)
    log.pop()
    for r in reqs:
        if bad == 'raise':
            c.failed(r, RuntimeError('planner crashed'), 0.5)
        else:
            assert c.answered(r, bad(r), 0.5) is None
    assert c.stats['plan_errors'] == 4 and c.stats['plans_accepted'] == 0
    assert all(lv == 'error' and message in t for lv, t in log.pop())
    assert not c.core.store.plans('intake', 'open')
    assert c.tick(1.0, True) == []                                # backing off (retry_min 1 s)
    again = c.tick(1.6, True)
    assert {(r.valve_kind, r.direction) for r in again} == KEYS
    for r in again:
        c.answered(r, PlanAnswer(False, 3, 'no'), 1.7)
    assert c.tick(3.0, True) == [] and len(c.tick(3.8, True)) == 4   # the backoff doubles (2 s)


def test_planner_away_keeps_the_covering_plans_and_reconnects():
    c, log = _client()
    for r in c.tick(0.0, True):
        c.answered(r, _answer(r), 0.5)
    log.pop()
    c.command_speed(3000.0)                        # a slower speed: the 6000 rpm plans cover it meanwhile
    assert c.tick(1.0, False) == []
    assert log.pop() == [('info', 'planner not available: keeping cached plans')]
    assert c.core.store.can_open('intake', 3000.0) and c.core.store.covering('intake', 'open', 3000.0).engine_speed_rpm == 6000.0
    assert c.tick(2.0, False) == [] and log.pop() == []           # said once
    back = c.tick(3.0, True)
    assert log.pop() == [('info', 'planner available')]
    assert {(r.valve_kind, r.direction, r.engine_speed_rpm) for r in back} == {k + (3001.0,) for k in KEYS}
    for r in back:
        c.answered(r, _answer(r), 3.5)
    assert c.core.store.covering('intake', 'open', 3000.0).engine_speed_rpm == 3001.0


def test_an_unanswered_request_times_out_and_is_asked_again():
    c, log = _client(plan_request_timeout=5.0)
    assert len(c.tick(0.0, True)) == 4
    assert c.tick(4.0, True) == []
    assert c.tick(5.5, True) == []                                # timed out at 5.5: now backing off 1 s
    assert len(c.tick(6.6, True)) == 4


# issue 12 item 12: an oversized plan is refused at the interface; checking a plan never touches the core
def test_a_plan_over_the_size_cap_is_rejected_before_it_is_built():
    import numpy as np
    c, log = _client()
    c.max_samples = 500
    r = c.tick(0.0, True)[0]
    a = _answer(r)
    huge = np.zeros(2_000_000)
    big = dataclasses.replace(a, plan={**a.plan, 'time': huge, 'theta_m': huge})
    checked = c.check(r, big)
    assert checked.plan is None and '2000000 samples' in checked.error and 'plans.max_samples = 500' in checked.error
    assert c.answered(r, big, 0.5) is None
    assert c.stats['plan_errors'] == 1 and c.core.counters['rejected_plans'] == 1
    assert any('max_samples' in text for level, text in log.pop() if level == 'error')


def test_checking_a_plan_leaves_the_core_alone_until_it_is_accepted():
    """check() (validation and resampling: any thread) changes nothing; accept() (the control thread) stores."""
    c, log = _client()
    r = c.tick(0.0, True)[0]
    version = c.core.store.version
    checked = c.check(r, _answer(r))
    assert checked.plan is not None and checked.plan.table is not None and not checked.error
    assert c.core.store.version == version and not c.core.store.plans(r.valve_kind, r.direction)
    assert c.stats['plans_accepted'] == 0 and (r.valve_kind, r.direction) in c.core.policy.inflight
    assert c.accept(r, checked, 0.5) is checked.plan
    assert c.core.store.plans(r.valve_kind, r.direction) == [checked.plan] and c.stats['plans_accepted'] == 1


def test_the_size_cap_is_a_driver_parameter():
    from ctamd_driver.parameters import SCHEMA
    assert SCHEMA['plans.max_samples'].default == 20000
    assert PlanClient(Log()).max_samples == 20000


def test_a_provisional_plan_is_used_asked_for_again_with_backoff_and_replaced_by_the_exact_one():
    c, log = _client()
    c.command_speed(3000.0)
    reqs = c.tick(0.0, True)
    for r in reqs:       # the planner's fallback: valid at that speed, an exact one is being polished
        assert c.answered(r, dataclasses.replace(_answer(r, ohmic_loss=0.4), provisional=True), 0.0).provisional
    rpm = reqs[0].engine_speed_rpm
    core = c.core
    assert core.store.can_open('intake', 3000.0)           # used at once
    assert core.store.covering('intake', 'open', 3000.0).provisional
    assert c.stats['plans_provisional'] == 4 and c.stats['provisional_held'] == 4
    # no request before the back-off (retry_min = 1 s), then the same speed again
    assert c.tick(0.5, True) == []
    again = c.tick(1.0, True)
    assert {(r.valve_kind, r.direction) for r in again} == KEYS and {r.engine_speed_rpm for r in again} == {rpm}
    assert c.stats['provisional_rerequests'] == 4
    # still provisional: the back-off doubles (2 s), no request flood in between
    for r in again:
        c.answered(r, dataclasses.replace(_answer(r, ohmic_loss=0.4), provisional=True), 1.0)
    assert all(c.tick(t, True) == [] for t in (1.5, 2.0, 2.9))
    again = c.tick(3.0, True)
    assert len(again) == 4 and c.stats['provisional_rerequests'] == 8
    lines = [t for lvl, t in log.pop() if 'provisional' in t]
    assert lines, 'provisional plans are logged'
    # the exact plan arrives: it replaces the provisional one of that speed, no more re-requests
    for r in again:
        p = c.answered(r, _answer(r, ohmic_loss=0.3), 3.0)
        assert not p.provisional
    used = core.store.covering('intake', 'open', 3000.0)
    assert not used.provisional and used.ohmic_loss == pytest.approx(0.3)
    assert [p.engine_speed_rpm for p in core.store.plans('intake', 'open')] == [rpm]
    assert c.stats['provisional_held'] == 0
    assert all(r.engine_speed_rpm == 6000.0 for t in (4.0, 10.0, 100.0) for r in c.tick(t, True))   # prefetch only
    assert c.stats['provisional_rerequests'] == 8
