"""The sim's configuration schema: one table, used by EngineSim and the node.

Every key is a dotted path (``drive.topology``) with a default, a type, a
description and an optional numeric range.  :func:`resolve` merges a (nested
or dotted) user mapping over the defaults and validates it; the node declares
one ROS parameter per key from the same table, so a ROS params file and an
in-process config dict use identical names:

    sim_node:
      ros__parameters:
        control_dt: 5.0e-5
        drive:
          topology: single_switch

Drive keys left at '' / 0 take the value of the actuator model file (the
ctamd_model YAML, section ``drive``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ctamd_model import ParameterError


@dataclass(frozen=True)
class Key:
    name: str
    default: object
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple = ()


SCHEMA: tuple[Key, ...] = (
    Key('model_file', '', "ctamd_model parameter YAML ('' = ctamd_model's config/actuator.yaml)"),
    Key('control_dt', 5.0e-5, 'control step, s (the lock-step period; default 20 kHz)', 1e-7, 1e-2),
    Key('control_rate_hz', 0.0, 'control (lock-step) rate, Hz; > 0 overrides control_dt (the suite shares '
        'it in the /** section)', 0.0, 1e7),
    Key('substeps', 4, 'RK4 sub-steps per control step', 1, 256),
    Key('backend', 'auto', "integrator backend: numpy (reference) | numba (compiled, same algorithm) | "
        "auto (numba when installed and the torque shapes are sinusoidal)", choices=('auto', 'numpy', 'numba')),
    # valve layout
    Key('valves.cylinders', 4, 'number of cylinders', 1, 16),
    Key('valves.firing_order', [1, 3, 4, 2], 'firing order (cylinder numbers); cylinder i fires at '
        'position·720/cylinders crank deg'),
    Key('valves.intake', ['a', 'b'], 'intake valve suffixes per cylinder'),
    Key('valves.exhaust', ['a', 'b'], 'exhaust valve suffixes per cylinder'),
    Key('valves.names', [''], "explicit valve list/order, names cyl<N>_<intake|exhaust>_<x> ([''] or [] = all)"),
    Key('initial_position', 'seat', 'where every valve starts, latched at zero current',
        choices=('seat', 'stop')),
    # drive
    Key('drive.topology', '', "h_bridge | asymmetric_half_bridge | single_switch ('' = model file)",
        choices=('', 'h_bridge', 'asymmetric_half_bridge', 'single_switch')),
    Key('drive.bus_voltage', 0.0, 'bus voltage, V (0 = model file)', 0.0, 1000.0),
    Key('drive.current_limit', 0.0, 'over-current trip level, A (0 = model file)', 0.0, 10000.0),
    Key('drive.current_sign', 0, 'current sign of the one-sign topologies, +1/-1 (0 = model file)', -1, 1),
    Key('drive.clamp_voltage', 0.0, 'single-switch turn-off clamp, V (0 = model file)', 0.0, 1000.0),
    Key('drive.pwm', False, 'resolve PWM switching at sub-step level instead of the averaged voltage'),
    Key('drive.pwm_frequency', 20000.0, 'PWM carrier frequency, Hz (centre-aligned)', 1.0, 1e7),
    # contacts
    Key('contact.restitution', 0.1, 'coefficient of restitution at the seat and the stop', 0.0, 0.99),
    Key('contact.latch_velocity', 2.0e-3, 'rebound speed below which the valve latches, m/s', 0.0, 10.0),
    Key('contact.bounce_band', 0.1, 'an impact is a new landing only after the valve was this fraction '
        'of full lift away from that contact; others are bounces', 0.0, 1.0),
    # effects (all off by default)
    Key('friction.viscous', 0.0, 'viscous friction at the rotor, N·m·s/rad', 0.0, 1e3),
    Key('friction.coulomb', 0.0, 'Coulomb friction at the rotor, N·m (smoothed by tanh)', 0.0, 1e3),
    Key('friction.coulomb_smoothing', 0.5, 'tanh velocity scale of the Coulomb friction, rad/s', 1e-6, 1e6),
    Key('gas.force_peak', 0.0, 'exhaust gas force on the valve when it leaves its seat, N (0 = off)', 0.0, 1e5),
    Key('gas.decay', 3.0e-4, 'decay time constant of the gas force, s', 1e-6, 1.0),
    Key('gas.window_start_deg', 90.0, 'the gas force can start from this crank angle after the '
        "cylinder's firing TDC, deg", 0.0, 720.0),
    Key('gas.window_end_deg', 270.0, '... until this crank angle after firing TDC, deg', 0.0, 720.0),
    Key('gas.loads_seat', False, 'true: inside the window the full gas force presses the closed valve on '
        'its seat, so the coil must overcome it to crack the valve open (the planner\'s gas model); '
        'false: the force only starts when the valve leaves its seat'),
    Key('mismatch.Kc', 1.0, 'plant Kc / nominal', 0.01, 100.0),
    Key('mismatch.Kt', 1.0, 'plant Kt / nominal', 0.01, 100.0),
    Key('mismatch.R', 1.0, 'plant R / nominal', 0.01, 100.0),
    Key('mismatch.L', 1.0, 'plant L / nominal', 0.01, 100.0),
    Key('mismatch.J', 1.0, 'plant J_eq / nominal (rotor and valve inertia)', 0.01, 100.0),
    Key('sensors.encoder_bits', 0, 'encoder resolution, bits per mechanical revolution (0 = ideal)', 0, 32),
    Key('sensors.current_noise', 0.0, 'current-sensor noise, A rms (seeded Gaussian)', 0.0, 1e3),
    Key('sensors.measure_velocity', True, 'publish the true rotor speed (false: NaN, the driver must estimate)'),
    Key('sensors.seed', 0, 'seed of the sensor-noise generator (reset() restarts it)', 0, 2 ** 31 - 1),
    # crank
    Key('crank.initial_speed_rpm', 6000.0, 'engine speed and speed command at start, rpm', 1e-3, 1e5),
    Key('crank.rate_limit', 5000.0, 'engine speed rate limit, rpm/s', 1e-3, 1e9),
    Key('crank.initial_angle_deg', 0.0, 'crank angle at start, deg (0 = cylinder 1 firing TDC)', 0.0, 720.0),
    # faults present from the start (names)
    Key('faults.stuck', [''], 'valves that do not move'),
    Key('faults.open_circuit', [''], 'valves with an open coil (I = 0)'),
    Key('faults.sensor_dropout', [''], 'valves whose measurements freeze'),
    Key('faults.overcurrent_trip', [''], 'valves whose drive starts tripped (de-energised)'),
    Key('impact_log_max', 100000, 'impacts kept in EngineSim.impacts (oldest dropped)', 0, 10 ** 8),
)

BY_NAME = {k.name: k for k in SCHEMA}


def defaults() -> dict:
    """Flat {dotted key: default} (lists copied)."""
    return {k.name: (list(k.default) if isinstance(k.default, list) else k.default) for k in SCHEMA}


def flatten(d: dict | None, prefix: str = '') -> dict:
    """{'a': {'b': 1}} → {'a.b': 1}; dotted keys pass through."""
    out = {}
    for k, v in (d or {}).items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def _check(key: Key, v):
    d = key.default
    if isinstance(d, bool):
        if not isinstance(v, bool):
            raise ParameterError(f'sim config {key.name}: expected true/false, got {v!r}')
        return v
    if isinstance(d, int):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v:
            raise ParameterError(f'sim config {key.name}: expected an integer, got {v!r}')
        v = int(v)
    elif isinstance(d, float):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ParameterError(f'sim config {key.name}: expected a finite number, got {v!r}')
        v = float(v)
    elif isinstance(d, str):
        if not isinstance(v, str):
            raise ParameterError(f'sim config {key.name}: expected a string, got {v!r}')
        if key.choices and v not in key.choices:
            raise ParameterError(f'sim config {key.name}: must be one of {key.choices}, got {v!r}')
        return v
    elif isinstance(d, list):
        if isinstance(v, (str, bytes)) or not hasattr(v, '__iter__'):
            raise ParameterError(f'sim config {key.name}: expected a list, got {v!r}')
        v = list(v)
        kind = type(d[0])
        for x in v:
            if kind is int and (isinstance(x, bool) or not isinstance(x, int)):
                raise ParameterError(f'sim config {key.name}: expected integers, got {x!r}')
            if kind is str and not isinstance(x, str):
                raise ParameterError(f'sim config {key.name}: expected strings, got {x!r}')
        if kind is str:
            v = [x for x in v if x != '']   # [''] is the "empty" spelling ROS parameters need
        return v
    if key.lo is not None and v < key.lo:
        raise ParameterError(f'sim config {key.name}: {v} is below the minimum {key.lo}')
    if key.hi is not None and v > key.hi:
        raise ParameterError(f'sim config {key.name}: {v} is above the maximum {key.hi}')
    return v


def resolve(user: dict | None = None) -> dict:
    """Defaults overlaid with ``user`` (nested or dotted), validated; flat dict."""
    cfg = defaults()
    cfg = {k: (_check(BY_NAME[k], v)) for k, v in cfg.items()}
    for k, v in flatten(user).items():
        if k not in BY_NAME:
            raise ParameterError(f'sim config: unknown key {k!r}; known: {sorted(BY_NAME)}')
        cfg[k] = _check(BY_NAME[k], v)
    if cfg['control_rate_hz'] > 0:
        cfg['control_dt'] = 1.0 / cfg['control_rate_hz']
    if cfg['gas.window_end_deg'] <= cfg['gas.window_start_deg']:
        raise ParameterError('sim config: gas.window_end_deg must exceed gas.window_start_deg')
    return cfg
