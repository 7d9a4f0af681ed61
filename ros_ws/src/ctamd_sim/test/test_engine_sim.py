"""EngineSim features: layout, config validation, crank, faults, gas force, sensors, determinism."""
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from ctamd_model import ParameterError
from ctamd_sim import (FAULT_OPEN_CIRCUIT, FAULT_OVERCURRENT_TRIP, FAULT_SENSOR_DROPOUT, FAULT_STUCK,
                       EngineSim)
from ctamd_sim import config as simcfg

ONE = {'valves.names': ['cyl1_exhaust_a']}
PULL = -24.0      # current_sign −1: this drives current in the allowed direction (pulls off a contact)


def test_default_layout_is_16_valves_firing_1342():
    sim = EngineSim()
    assert sim.n_valves == 16
    assert sim.valve_names[:4] == ('cyl1_intake_a', 'cyl1_intake_b', 'cyl1_exhaust_a', 'cyl1_exhaust_b')
    tdc = dict(zip(sim.layout.cylinders, sim.layout.firing_tdc_deg))
    assert tdc == {1: 0.0, 3: 180.0, 4: 360.0, 2: 540.0}
    m = sim.measurement
    assert m.step == 0 and m.seated.all() and not m.at_stop.any() and np.all(np.isnan(m.last_impact_velocity))


def test_config_is_validated_and_sim_yaml_lists_every_key():
    with pytest.raises(ParameterError, match='unknown key'):
        EngineSim({'drive': {'topolgy': 'h_bridge'}})
    with pytest.raises(ParameterError, match='below the minimum'):
        EngineSim({'substeps': 0})
    with pytest.raises(ParameterError, match='must be one of'):
        EngineSim({'drive.topology': 'half_bridge'})
    with pytest.raises(ParameterError, match='valve name'):
        EngineSim({'valves.names': ['cyl9_intake_a']})
    with pytest.raises(ParameterError, match='unknown valve'):
        EngineSim({'faults.stuck': ['cyl1_intake_z']})
    f = Path(__file__).resolve().parents[1] / 'config' / 'sim.yaml'
    params = yaml.safe_load(f.read_text())['sim']['ros__parameters']
    flat = simcfg.flatten(params)
    assert {k.name for k in simcfg.SCHEMA} <= set(flat)
    assert {k: flat[k] for k in simcfg.BY_NAME} == {k: v for k, v in simcfg.defaults().items()
                                                   if k != 'backend'} | {'backend': 'auto'}


def test_drive_overrides_and_mismatch():
    sim = EngineSim({'drive': {'topology': 'single_switch', 'bus_voltage': 36.0}, 'mismatch': {'Kc': 0.9, 'J': 1.1}})
    assert sim.drive_params.topology == 'single_switch' and sim.drive_params.bus_voltage == 36.0
    assert sim.params.Kc == pytest.approx(0.9 * sim.nominal.Kc)
    assert sim.params.J_eq == pytest.approx(1.1 * sim.nominal.J_eq)


def test_crank_rate_limit_and_wrap():
    sim = EngineSim({'valves.names': ['cyl1_intake_a'], 'crank': {'initial_speed_rpm': 1000.0,
                                                                  'rate_limit': 10000.0}})
    sim.set_speed_command(2000.0)
    for _ in range(1000):                       # 50 ms: +500 rpm
        sim.step([0.0])
    assert sim.engine_speed_rpm == pytest.approx(1500.0)
    # angle = ∫6·rpm dt = 6·(1000·0.05 + 0.5·10000·0.05²) = 375 deg
    assert sim.crank_angle_deg == pytest.approx(375.0)
    for _ in range(2000):
        sim.step([0.0])
    assert sim.engine_speed_rpm == 2000.0
    assert 0 <= sim.crank_angle_deg < 720 and sim.engine_cycle >= 1
    with pytest.raises(ParameterError):
        sim.set_speed_command(float('nan'))


def pull_off(sim, steps=8):
    for _ in range(steps):
        sim.step(np.full(sim.n_valves, PULL))


def test_stuck_valve_does_not_move_and_open_coil_carries_no_current():
    sim = EngineSim({'valves.names': ['cyl1_intake_a', 'cyl1_intake_b'], 'faults.stuck': ['cyl1_intake_a']})
    pull_off(sim, 8)          # 0.4 ms at 24 V: ~66 A, below the model's current limit
    for _ in range(12):
        sim.step([0.0, 0.0])
    ts = sim.true_state
    assert ts.lift[0] == 0.0 and ts.omega_m[0] == 0.0 and ts.lift[1] > 0
    assert sim.measurement.fault.tolist() == [FAULT_STUCK, 0]
    sim.reset()
    sim.set_fault('cyl1_intake_b', FAULT_OPEN_CIRCUIT)
    pull_off(sim, 8)
    assert sim.true_state.current[1] == 0.0 and sim.true_state.lift[1] == 0.0
    sim.set_fault(None, 0)
    assert not sim.fault_codes.any()
    with pytest.raises(KeyError):
        sim.set_fault('nope', FAULT_STUCK)


def test_sensor_dropout_freezes_the_measurement():
    sim = EngineSim({'valves.names': ['cyl1_intake_a', 'cyl1_intake_b']})
    pull_off(sim, 4)
    frozen = sim.measurement
    sim.set_fault('cyl1_intake_a', FAULT_SENSOR_DROPOUT)
    pull_off(sim, 4)
    for _ in range(6):
        sim.step([0.0, 0.0])
    m = sim.measurement
    assert m.fault[0] == FAULT_SENSOR_DROPOUT
    assert m.theta_m[0] == frozen.theta_m[0] and m.current[0] == frozen.current[0]
    assert m.theta_m[1] != frozen.theta_m[1]
    assert sim.true_state.theta_m[0] != frozen.theta_m[0]     # the plant itself moves on


@pytest.mark.parametrize('topology', ['h_bridge', 'single_switch'])
def test_overcurrent_trip_de_energises(topology):
    sim = EngineSim({'valves.names': ['cyl1_intake_a'], 'drive': {'topology': topology, 'current_limit': 5.0},
                     'faults.stuck': ['cyl1_intake_a']})
    pull_off(sim, 40)
    assert sim.measurement.fault[0] == FAULT_OVERCURRENT_TRIP
    assert sim.counters['overcurrent_trips'] == 1
    peak = abs(sim.true_state.current[0])
    for _ in range(200):
        sim.step([PULL])                                      # still commanded: ignored
    assert sim.true_state.current[0] == 0.0 and peak < 6.0
    sim.set_fault('cyl1_intake_a', 0)                          # clear: drives again
    sim.step([PULL])
    assert sim.true_state.current[0] < 0.0


def test_gas_force_opposes_the_exhaust_opening_and_the_seat_carries_it():
    def run(force, start=0.0, end=720.0):
        sim = EngineSim(dict(ONE, **{'drive.topology': 'asymmetric_half_bridge'},
                             gas={'force_peak': force, 'decay': 3e-4, 'window_start_deg': start,
                                  'window_end_deg': end}))
        lifts = np.array([sim.step([PULL if k < 8 else 24.0]).lift[0] for k in range(300)])
        return lifts, sim
    free, s0 = run(0.0)
    gas, s1 = run(150.0)
    full = s0.params.full_lift
    half = [int(np.argmax(x > 0.5 * full)) for x in (free, gas)]
    assert half[1] > half[0]                                   # the blow-down slows the opening
    land = [next(e.velocity for e in s.impacts if e.contact == 'stop') for s in (s0, s1)]
    assert land[1] < land[0]
    assert np.all(gas >= 0.0)                                  # never through the seat
    assert any(e.contact == 'seat' and not e.landing for e in s1.impacts)   # pushed back: seat carried it
    blocked, s2 = run(400.0)                                   # too strong for this pulse: stays shut
    assert blocked.max() < 0.01 * full and s2.true_state.latched[0] == -1
    out, _ = run(400.0, 400.0, 500.0)                          # outside the crank window: no force
    assert np.array_equal(out, free)


def test_sensors_quantise_and_noise_deterministically():
    cfg = {'valves.names': ['cyl1_intake_a', 'cyl2_intake_a'], 'sensors': {'encoder_bits': 14,
                                                                            'current_noise': 0.1, 'seed': 5}}
    a, b = EngineSim(cfg), EngineSim(cfg)
    q = 2 * math.pi / 2 ** 14
    for k in range(50):
        v = np.full(2, PULL if k < 8 else 0.0)
        ma, mb = a.step(v), b.step(v)
        assert np.array_equal(ma.theta_m, mb.theta_m) and np.array_equal(ma.current, mb.current)
        assert np.allclose(ma.theta_m / q, np.round(ma.theta_m / q))
        assert np.max(np.abs(ma.theta_m - a.true_state.theta_m)) <= q / 2 + 1e-15
    assert np.std(ma.current - a.true_state.current) > 0
    a.reset()
    m0 = a.step(np.full(2, PULL))
    b.reset()
    assert np.array_equal(m0.current, b.step(np.full(2, PULL)).current)   # reset restarts the RNG
    c = EngineSim(dict(cfg, **{'sensors.measure_velocity': False}))
    assert np.all(np.isnan(c.step(np.zeros(2)).omega_m))


def test_nan_inf_over_range_commands_are_clamped_and_counted():
    sim = EngineSim({'valves.names': ['cyl1_intake_a', 'cyl1_intake_b', 'cyl2_intake_a']})
    m = sim.step([np.nan, np.inf, -100.0])
    assert m.voltage.tolist() == [0.0, 24.0, -24.0]
    assert sim.counters['clamped_commands'] == 3
    assert np.all(np.isfinite(sim.true_state.current))
    with pytest.raises(ValueError):
        sim.step([0.0, 0.0])


def test_pwm_averages_to_the_averaged_model():
    """PWM at 20 kHz with 8 sub-steps: the current ripples, its mean tracks the averaged drive."""
    base = {'valves.names': ['cyl1_intake_a'], 'substeps': 8, 'faults.stuck': ['cyl1_intake_a']}
    avg, pwm = EngineSim(base), EngineSim(dict(base, **{'drive.pwm': True}))
    for _ in range(200):
        avg.step([-6.0])
        pwm.step([-6.0])
    assert pwm.measurement.voltage[0] == pytest.approx(-6.0)
    assert pwm.true_state.current[0] == pytest.approx(avg.true_state.current[0], rel=0.05)


@pytest.mark.parametrize('backend', ['numpy', 'numba'])
def test_gas_loads_the_closed_seat_until_the_coil_overcomes_it(backend):
    """gas.loads_seat: in the window the closed valve carries F_peak on its seat; it leaves only once
    the coil torque exceeds cogging + gas torque, and then meets the full force, decaying."""
    if backend == 'numba':
        pytest.importorskip('numba')
    force = 150.0

    def run(loads, force=force, start=0.0, end=720.0):
        sim = EngineSim(dict(ONE, backend=backend, **{'drive.topology': 'asymmetric_half_bridge'},
                             gas={'force_peak': force, 'decay': 3e-4, 'window_start_deg': start,
                                  'window_end_deg': end, 'loads_seat': loads}))
        cur, lifts = [sim.true_state.current[0]], []
        for k in range(400):
            m = sim.step([PULL if k < 60 else 24.0])
            cur.append(sim.true_state.current[0])
            lifts.append(m.lift[0])
        return np.array(cur), np.array(lifts), sim
    p = EngineSim(ONE).params
    from ctamd_model import cogging_torque, torque_factor
    breakaway = (abs(float(cogging_torque(p, p.theta_m_seat))) + force * p.r) / abs(float(torque_factor(p, p.theta_m_seat)))
    cur0, lift0, s0 = run(False)
    cur1, lift1, s1 = run(True)
    t0, t1 = (next(t for t, _, side in s.plant.releases if side == -1) for s in (s0, s1))   # leaving the seat
    k0, k1 = (int(t // s0.dt) for t in (t0, t1))
    assert lift1.max() > 0.5 * s1.params.full_lift                # it does open, later
    assert k1 > k0
    # it left within the control step in which the current crossed the breakaway value
    assert abs(cur1[k1]) <= breakaway <= abs(cur1[k1 + 1]), (cur1[k1:k1 + 2], breakaway)
    assert abs(cur0[k0 + 1]) < 0.5 * breakaway                    # without the load it left far below that
    assert np.all(lift1 >= 0.0)
    # outside the window the seat carries nothing: the same as no gas at all
    _, out, _ = run(True, start=400.0, end=500.0)
    _, none, _ = run(False, force=0.0)
    assert np.array_equal(out, none)
