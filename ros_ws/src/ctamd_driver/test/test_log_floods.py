"""Issue 12 item 6: lines that repeat every engine cycle are throttled per kind, with a summary.

Before: "no covering plan" was logged once per valve, 16 lines per engine
cycle, and every event outside the limits was one warning (about 1000 a
minute in a baseline run).
"""
import numpy as np
import pytest

from ctamd_driver.driver_core import DriverConfig, DriverCore, EngineInput
from ctamd_driver.log_throttle import LogThrottle

from conftest import quintic_plan

NAMES = [f'cyl{c}_{k}_{s}' for c in range(1, 5) for k in ('intake', 'exhaust') for s in 'ab']
DT = 50e-6


class M:
    """An ActuatorState-like measurement: every valve latched closed, whatever the voltage."""

    def __init__(self, step, p, n):
        self.step, self.time = step, step * DT
        self.theta_m = np.full(n, p.theta_m_seat)
        self.current = np.zeros(n)
        self.lift = np.zeros(n)
        self.voltage = np.zeros(n)
        self.seated = np.ones(n, bool)
        self.at_stop = np.zeros(n, bool)
        self.fault = np.zeros(n, np.uint8)
        self.last_impact_velocity = np.full(n, np.nan)
        self.impact_count = np.zeros(n, np.uint32)


def run(core, p, cycles, rpm=6000.0, k0=0, reset_each_cycle=False):
    lines = []
    steps_per_cycle = int(round(720.0 / (6.0 * rpm) / DT))
    k = k0
    for _ in range(cycles):
        for _ in range(steps_per_cycle):
            core.step(M(k, p, len(NAMES)), EngineInput((k * 6.0 * rpm * DT) % 720, rpm, 0, k))
            lines += core.log
            core.log.clear()
            k += 1
        if reset_each_cycle:
            core.reset_faults()
    return lines, k


def test_no_covering_plan_is_one_line_then_a_summary(actuator):
    core = DriverCore(NAMES)
    lines, k = run(core, actuator, cycles=5)            # 0.1 s: 5 cycles x 16 skipped openings
    assert core.counters['missed_openings'] >= 64
    skipped = [ln for ln in lines if 'no covering plan' in ln]
    assert len(skipped) == 1, skipped[:5]
    # the window (2 s of driver time) closes: one summary with the count and the valves
    m = M(int(2.5 / DT), actuator, len(NAMES))
    core.step(m, EngineInput(0.0, 6000.0, 0, m.step))
    summary = [ln for ln in core.log if 'no covering plan' in ln and 'more in the last' in ln]
    n = core.counters['missed_openings'] - 1
    assert len(summary) == 1 and f': {n} more in the last 2 s on 16 valves (' in summary[0], core.log
    assert summary[0].endswith(' and 12 more)'), summary


def test_events_outside_the_limits_are_throttled(actuator):
    # the valves never move: every opening misses its landing, is outside the limits and faults;
    # a reset each cycle lets the next cycle's openings start again
    core = DriverCore(NAMES, config=DriverConfig())
    for kind in ('intake', 'exhaust'):
        for d in ('open', 'close'):
            core.add_plan(quintic_plan(kind, d))
    lines, _ = run(core, actuator, cycles=4, reset_each_cycle=True)
    out = [e for e in core.pop_events() if not e.within_limits]
    assert len(out) > 16
    logged = [ln for ln in lines if 'outside the limits' in ln]
    assert len(logged) == 1, logged[:5]


def test_the_throttle_logs_the_first_line_counts_the_rest_and_summarises():
    th = LogThrottle(window_s=1.0)
    assert th.note('skip', 0.0, 'a skipped', 'a') == ['a skipped']
    assert th.note('skip', 0.1, 'b skipped', 'b') == []
    assert th.note('other', 0.2, 'other line') == ['other line']
    assert th.note('skip', 0.5, 'b skipped', 'b') == []
    assert th.flush(0.9) == []
    assert th.flush(1.0) == ['skip: 2 more in the last 1 s on 1 valve (b)']
    assert th.note('skip', 1.5, 'c skipped', 'c') == ['c skipped']      # a new window
    assert th.note('skip', 1.75, 'd skipped', 'd') == []
    assert th.flush(0.0, force=True) == ['skip: 1 more in the last 0.25 s on 1 valve (d)']   # end of run
    assert th.flush(9.0) == []
    assert th.suppressed == 3
    with pytest.raises(ValueError):
        LogThrottle(0.0)
