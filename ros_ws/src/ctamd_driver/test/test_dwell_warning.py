"""Issue 12 item 8: the dwell warning ("closings will start up to N deg late") does not depend on
the order in which plans arrive.

Before: it was checked with whatever plans the store had when each plan came,
so an opening plan that came before its closing plan was judged against a
slower speed's closing plan (another number), and a pair could warn twice.
"""
import dataclasses
import itertools

from ctamd_driver.driver_core import DriverConfig, DriverCore

from conftest import quintic_plan

# (rpm, direction, duration): the 5000 rpm plans take longer
SPEC = [(6000.0, 'open', 4.5e-3), (6000.0, 'close', 4.5e-3), (5000.0, 'open', 5.2e-3), (5000.0, 'close', 5.2e-3)]


def warnings_after(order):
    cfg = DriverConfig()
    # an open-close spacing too short for these plans: each speed's pair warns
    cfg = dataclasses.replace(cfg, timing=dataclasses.replace(cfg.timing,
                                                              intake_close_deg=cfg.timing.intake_open_deg + 180))
    core = DriverCore(['cyl1_intake_a'], config=cfg)
    for i in order:
        rpm, direction, duration = SPEC[i]
        core.add_plan(quintic_plan('intake', direction, rpm=rpm, T=duration))
    return core, sorted(line for line in core.log if 'do not fit the valve timing' in line)


def test_the_dwell_warning_is_the_same_whatever_the_order_of_the_plans():
    seen = {tuple(warnings_after(order)[1]) for order in itertools.permutations(range(len(SPEC)))}
    assert len(seen) == 1, '\n'.join(map(str, seen))
    lines = seen.pop()
    assert [ln.split(' do not fit')[0] for ln in lines] == ['intake plans at 5000 rpm', 'intake plans at 6000 rpm']


def test_the_warning_gives_the_pairs_own_number():
    core, lines = warnings_after(range(len(SPEC)))
    for rpm, line in zip((5000.0, 6000.0), lines):
        assert f'up to {-core.dwell_deg("intake", rpm):.1f} crank deg late' in line
