"""The EngineSim configuration: one :class:`ctamd_runtime.schema.Schema`, used by EngineSim and the node.

Every key is a dotted path (``drive.topology``); :func:`resolve` merges a
(nested or dotted) user mapping over the defaults and validates it.  The node
(:mod:`ctamd_sim.parameters`) declares one ROS parameter per key from the same
table, so a ROS params file and an in-process config dict use identical names:

    sim:
      ros__parameters:
        control_rate_hz: 20000.0
        drive:
          topology: single_switch

Drive keys left at '' / 0 take the value of the actuator model file (the
ctamd_model YAML, section ``drive``).  ``control_dt`` 0 means 1/control_rate_hz,
the suite-wide rate.
"""
from __future__ import annotations

from ctamd_model import ParameterError
from ctamd_runtime.schema import SHARED, ConfigError, Param, Schema, flatten  # noqa: F401  (flatten: API)


def _check(cfg):
    if 0.0 < cfg['control_dt'] < 1e-7:
        raise ConfigError(f"control_dt {cfg['control_dt']} s is below 1e-7 s (0 = 1/control_rate_hz)")
    if cfg['gas.window_end_deg'] <= cfg['gas.window_start_deg']:
        raise ConfigError('gas.window_end_deg must exceed gas.window_start_deg')


SCHEMA = Schema('sim', (
    SHARED['model_file'],
    SHARED['control_rate_hz'],
    Param('control_dt', 0.0, 'control step, the lock-step period (0 = 1/control_rate_hz; set, it wins)',
          unit='s', lo=0.0, hi=1e-2),
    Param('substeps', 4, 'RK4 sub-steps per control step', lo=1, hi=256),
    Param('backend', 'auto', 'integrator backend: numpy (reference), numba (compiled, same algorithm), '
          'auto (numba when installed and the torque shapes are sinusoidal)', choices=('auto', 'numpy', 'numba')),
    # valve layout
    Param('valves.cylinders', 4, 'number of cylinders', lo=1, hi=16),
    Param('valves.firing_order', [1, 3, 4, 2], 'firing order (cylinder numbers); cylinder i fires at '
          'position·720/cylinders crank deg'),
    Param('valves.intake', ['a', 'b'], 'intake valve suffixes per cylinder'),
    Param('valves.exhaust', ['a', 'b'], 'exhaust valve suffixes per cylinder'),
    Param('valves.names', [''], "explicit valve list/order, names cyl<N>_<intake|exhaust>_<x> ([''] or [] = all)"),
    Param('initial_position', 'seat', 'where every valve starts, latched at zero current', choices=('seat', 'stop')),
    # drive
    Param('drive.topology', '', "drive topology ('' = model file)",
          choices=('', 'h_bridge', 'asymmetric_half_bridge', 'single_switch')),
    Param('drive.bus_voltage', 0.0, 'bus voltage (0 = model file)', unit='V', lo=0.0, hi=1000.0),
    Param('drive.current_limit', 0.0, 'over-current trip level (0 = model file)', unit='A', lo=0.0, hi=10000.0),
    Param('drive.current_sign', 0, 'current sign of the one-sign topologies, +1/-1 (0 = model file)', lo=-1, hi=1),
    Param('drive.clamp_voltage', 0.0, 'single-switch turn-off clamp (0 = model file)', unit='V', lo=0.0, hi=1000.0),
    Param('drive.pwm', False, 'resolve PWM switching at sub-step level instead of the averaged voltage'),
    Param('drive.pwm_frequency', 20000.0, 'PWM carrier frequency (centre-aligned)', unit='Hz', lo=1.0, hi=1e7),
    # contacts
    Param('contact.restitution', 0.1, 'coefficient of restitution at the seat and the stop', lo=0.0, hi=0.99),
    Param('contact.latch_velocity', 2.0e-3, 'rebound speed below which the valve latches', unit='m/s',
          lo=0.0, hi=10.0),
    Param('contact.bounce_band', 0.1, 'an impact is a new landing only after the valve was this fraction '
          'of full lift away from that contact; others are bounces', lo=0.0, hi=1.0),
    # effects (all off by default)
    Param('friction.viscous', 0.0, 'viscous friction at the rotor', unit='N·m·s/rad', lo=0.0, hi=1e3),
    Param('friction.coulomb', 0.0, 'Coulomb friction at the rotor (smoothed by tanh)', unit='N·m', lo=0.0, hi=1e3),
    Param('friction.coulomb_smoothing', 0.5, 'tanh velocity scale of the Coulomb friction', unit='rad/s',
          lo=1e-6, hi=1e6),
    Param('gas.force_peak', 0.0, 'exhaust gas force on the valve when it leaves its seat (0 = off)', unit='N',
          lo=0.0, hi=1e5),
    Param('gas.decay', 3.0e-4, 'decay time constant of the gas force', unit='s', lo=1e-6, hi=1.0),
    Param('gas.window_start_deg', 90.0, "the gas force can start from this crank angle after the cylinder's "
          'firing TDC', unit='deg', lo=0.0, hi=720.0),
    Param('gas.window_end_deg', 270.0, '... until this crank angle after firing TDC', unit='deg', lo=0.0, hi=720.0),
    Param('gas.loads_seat', False, 'true: inside the window the full gas force presses the closed valve on '
          "its seat, so the coil must overcome it to crack the valve open (the planner's gas model); "
          'false: the force only starts when the valve leaves its seat'),
    Param('mismatch.Kc', 1.0, 'plant Kc / nominal', lo=0.01, hi=100.0),
    Param('mismatch.Kt', 1.0, 'plant Kt / nominal', lo=0.01, hi=100.0),
    Param('mismatch.R', 1.0, 'plant R / nominal', lo=0.01, hi=100.0),
    Param('mismatch.L', 1.0, 'plant L / nominal', lo=0.01, hi=100.0),
    Param('mismatch.J', 1.0, 'plant J_eq / nominal (rotor and valve inertia)', lo=0.01, hi=100.0),
    Param('sensors.encoder_bits', 0, 'encoder resolution, bits per mechanical revolution (0 = ideal)', lo=0, hi=32),
    Param('sensors.current_noise', 0.0, 'current-sensor noise, rms (seeded Gaussian)', unit='A', lo=0.0, hi=1e3),
    Param('sensors.measure_velocity', True, 'publish the true rotor speed (false: NaN, the driver must estimate)'),
    Param('sensors.seed', 0, 'seed of the sensor-noise generator (reset() restarts it)', lo=0, hi=2 ** 31 - 1),
    # crank
    Param('crank.initial_speed_rpm', 6000.0, 'engine speed and speed command at start', unit='rpm',
          lo=1e-3, hi=1e5),
    Param('crank.rate_limit', 5000.0, 'engine speed rate limit', unit='rpm/s', lo=1e-3, hi=1e9),
    Param('crank.initial_angle_deg', 0.0, 'crank angle at start (0 = cylinder 1 firing TDC)', unit='deg',
          lo=0.0, hi=720.0),
    # faults present from the start (names)
    Param('faults.stuck', [''], 'valves that do not move'),
    Param('faults.open_circuit', [''], 'valves with an open coil (I = 0)'),
    Param('faults.sensor_dropout', [''], 'valves whose measurements freeze'),
    Param('faults.overcurrent_trip', [''], 'valves whose drive starts tripped (de-energised)'),
    Param('impact_log_max', 100000, 'impacts kept in EngineSim.impacts (oldest dropped)', lo=0, hi=10 ** 8),
), check=_check)

BY_NAME = SCHEMA.by_name


def defaults() -> dict:
    """Flat {dotted key: default} (lists copied)."""
    return SCHEMA.defaults()


def resolve(user: dict | None = None) -> dict:
    """Defaults overlaid with ``user`` (nested or dotted), validated; flat dict with ``control_dt`` set."""
    try:
        cfg = SCHEMA.resolve(user, base=defaults())
    except ConfigError as e:
        raise ParameterError(str(e)) from None     # EngineSim's one error type
    if cfg['control_dt'] == 0.0:
        cfg['control_dt'] = 1.0 / cfg['control_rate_hz']
    return cfg
