"""Per-event metrics from step-by-step accumulation."""
import numpy as np
import pytest

from ctamd_model import ActuatorParams
from ctamd_model.metrics import ohmic_loss, t_5_95
from ctamd_driver.events import EventRecorder

from conftest import quintic_plan


@pytest.mark.parametrize('direction', ['open', 'close'])
def test_recorder_matches_batch_metrics(direction):
    p = ActuatorParams()
    plan = quintic_plan(direction=direction, dt=10e-6)
    rec = EventRecorder(['cyl1_intake_a', 'cyl1_exhaust_a'], ['intake', 'exhaust'], p.R, p.full_lift)
    rec.start(0, 0.0, plan.lift[0], plan.current[0], direction == 'open', method='test',
              t_5_95_limit=3.5e-3, landing_velocity_limit=0.3, planned_ohmic_loss=1.0)
    n = plan.time.size
    for k in range(1, n):
        impact = np.array([0.12 if k == n - 1 else np.nan, 9.9])
        ref = np.array([plan.lift[k] + (2e-4 if k == 50 else 0.0), 0.0])
        rec.update(plan.time[k], np.array([plan.lift[k], 0.0]), ref, np.array([plan.current[k], 0.0]),
                   np.array([plan.voltage[k], 0.0]), impact)
    m = rec.finish(0, plan.time[-1], completed=True)
    assert m.t_5_95 == pytest.approx(float(t_5_95(plan.time, plan.lift, p.full_lift, direction == 'open')),
                                     rel=1e-6)
    assert m.ohmic_loss == pytest.approx(float(ohmic_loss(p, plan.time, plan.current)), rel=1e-9)
    assert m.supply_energy == pytest.approx(float(np.trapezoid(plan.voltage * plan.current, plan.time)), rel=2e-3)
    assert m.landing_velocity == 0.12
    assert m.max_tracking_error == pytest.approx(2e-4)
    assert m.direction == direction and m.valve_name == 'cyl1_intake_a'
    assert m.t_5_95_ok and m.landing_ok and m.within_limits
    assert not rec.active[1]   # the inactive valve accumulated nothing
    assert rec.ohmic[1] == 0.0


def test_fallback_landing_velocity_and_failed_event():
    p = ActuatorParams()
    rec = EventRecorder(['cyl1_intake_a'], ['intake'], p.R, p.full_lift, single_switch=True,
                        bus_voltage=24.0, clamp_voltage=24.0, current_sign=-1)
    rec.start(0, 0.0, 0.0, -10.0, True, t_5_95_limit=3.5e-3, landing_velocity_limit=0.3)
    # V = +24 V with I < 0 is the switch off (all clamp): nothing from the bus
    rec.update(1e-4, np.array([1e-3]), np.array([1e-3]), np.array([-10.0]), np.array([24.0]),
               np.array([np.nan]))
    assert rec.supply[0] == 0.0
    # V = 0 is 50 % duty: the bus gives 0.5·24 V·10 A for 0.1 ms
    rec.update(2e-4, np.array([1e-3]), np.array([1e-3]), np.array([-10.0]), np.array([0.0]),
               np.array([np.nan]))
    m = rec.finish(0, 2e-4, completed=False, fallback_landing_velocity=-0.4)
    assert m.landing_velocity == 0.4 and not m.landing_ok and not m.within_limits
    assert m.supply_energy == pytest.approx(0.5 * 24.0 * 10.0 * 1e-4)
    assert np.isnan(m.t_5_95) and not m.t_5_95_ok
