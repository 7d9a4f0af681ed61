"""The driver's parameters: one table (``SCHEMA``), and the typed configs built from it.

Every default, unit and range of the driver lives here.  DriverConfig,
TimingParams and SupervisorParams take their defaults from this table and
check their fields against it (:func:`check_fields`); the gains' defaults are
ControllerGains' own.  The node declares the table with
``ctamd_runtime.run.declare_schema`` and turns the resolved values into a
DriverConfig with ``DriverConfig.from_params``.  All are read once at start-up.
"""
from __future__ import annotations

import dataclasses

from ctamd_model import SuiteParams, load_suite
from ctamd_runtime.speed import MAX_SPEED_RPM
from ctamd_runtime.schema import SHARED_ON_SIM_TIME, ConfigError, Param, Schema, model_overrides

from .controller import ControllerGains

_G = ControllerGains()
PLAN_METHODS = ('', 'nelder_mead', 'reference', 'baseline')


def _bandwidths_below_nyquist(cfg: dict):
    nyquist = cfg['control_rate_hz'] / 2
    for k in ('observer.bandwidth_hz', 'gains.position_bandwidth_hz', 'gains.current_bandwidth_hz'):
        if cfg[k] >= nyquist:
            raise ConfigError(f'{k} = {cfg[k]:g} Hz must be below half the control rate ({nyquist:g} Hz)')
    if cfg['plans.retry_max'] < cfg['plans.retry_min']:
        raise ConfigError(f"plans.retry_max = {cfg['plans.retry_max']:g} s must be >= plans.retry_min = "
                          f"{cfg['plans.retry_min']:g} s")


SCHEMA = Schema('driver', (
    SHARED_ON_SIM_TIME,                  # the driver follows /clock unless told otherwise
    Param('plan_method', '', "planner method to request ('' = the planner's default)", choices=PLAN_METHODS),
    Param('valve_names', [''], "valves in ActuatorState order ([''] = take them from the first actuator state)"),
    Param('exhaust_gas_force_peak', 0.0, 'known exhaust gas force told to the planner for exhaust opening',
          unit='N', lo=0.0),
    Param('exhaust_gas_force_decay', 0.0, 'its decay time constant (0 = planner default)', unit='s', lo=0.0),
    Param('timing.firing_order', [1, 3, 4, 2], 'firing order (cylinder numbers)', lo=1),
    Param('timing.exhaust_open_deg', 120.0, "exhaust: crank angle of its cylinder's cycle at which the lift "
          'rises through open_ref_fraction', unit='deg'),
    Param('timing.exhaust_close_deg', 400.0, 'exhaust: lift falls through close_ref_fraction', unit='deg'),
    Param('timing.intake_open_deg', 330.0, 'intake open angle (same meaning)', unit='deg'),
    Param('timing.intake_close_deg', 610.0, 'intake close angle (same meaning)', unit='deg'),
    Param('timing.open_ref_fraction', 0.5, 'lift fraction reached at the open angle', lo=0.05, hi=0.95),
    Param('timing.close_ref_fraction', 0.5, 'lift fraction passed at the close angle', lo=0.05, hi=0.95),
    Param('timing.max_late_deg', 3.0, 'an opening later than this is skipped', unit='deg', lo=0.0),
    Param('timing.start_guard_deg', 180.0, 'first opening after start lies this far ahead', unit='deg', lo=0.0),
    Param('gains.position_bandwidth_hz', _G.position_bandwidth_hz, 'position/velocity PD natural frequency',
          unit='Hz', lo=1.0),
    Param('gains.position_damping', _G.position_damping, 'PD damping ratio', lo=0.01, hi=10.0),
    Param('gains.disturbance_gain', _G.disturbance_gain, 'cancellation of the observed disturbance',
          lo=0.0, hi=1.0),
    Param('gains.fb_epsilon', _G.fb_epsilon, 'regularisation of 1/f_e near mid-stroke (fraction of Kt)',
          lo=1e-3, hi=10.0),
    Param('gains.fb_current_max', _G.fb_current_max, 'feedback current cap', unit='A', lo=0.0),
    Param('gains.current_bandwidth_hz', _G.current_bandwidth_hz, 'current PI crossover', unit='Hz', lo=1.0),
    Param('gains.current_margin', _G.current_margin, 'current reference limit, fraction of the drive limit',
          lo=0.01, hi=1.0),
    Param('gains.current_guard', _G.current_guard, 'one-step current guard, fraction of the drive limit',
          lo=0.01, hi=1.0),
    Param('gains.voltage_margin', _G.voltage_margin, 'voltage limit, fraction of the bus', lo=0.01, hi=1.0),
    Param('observer.bandwidth_hz', 600.0, 'observer bandwidth', unit='Hz', lo=1.0),
    Param('observer.disturbance', True, 'estimate a lumped disturbance torque'),
    Param('learning.enabled', False, 'cycle-to-cycle iterative learning of the feedforward'),
    Param('learning.gain', 0.5, 'ILC gain', lo=0.0, hi=1.0),
    Param('learning.lead_steps', 2, 'ILC phase lead', unit='steps', lo=0, hi=1000),
    Param('learning.smooth_steps', 5, 'ILC zero-phase smoothing width', unit='steps', lo=1, hi=1000),
    Param('learning.max_current', 30.0, 'ILC correction limit', unit='A', lo=0.0),
    Param('supervisor.overcurrent_a', 0.0, "over-current fault level (0 = the drive's limit)", unit='A', lo=0.0),
    Param('supervisor.tracking_tol_m', 1.0e-3, 'tracking error tolerance, of lift', unit='m', lo=1e-6, hi=0.1),
    Param('supervisor.tracking_debounce_steps', 3, 'consecutive steps beyond it', unit='steps', lo=1),
    Param('supervisor.hard_landing_velocity', 0.6, 'hard landing fault level', unit='m/s', lo=1e-3),
    Param('supervisor.landing_timeout_s', 1.0e-3, 'missed landing after plan end + this', unit='s', lo=1e-6),
    Param('supervisor.sensor_nan_steps', 20, 'NaN samples in a row before a sensor fault', unit='steps', lo=1),
    Param('supervisor.stale_timeout_s', 2.0, 'no actuator state for this long (wall clock): fault', unit='s',
          lo=1e-3),
    Param('supervisor.stale_recovery_steps', 200, 'STALE_STATE clears by itself after this many states with '
          'every valve latched and healthy (0 = only reset_faults clears it)', unit='steps', lo=0),
    Param('wait_for_subscribers', 1, 'answer the first actuator state only once actuator/command has this many '
          'subscribers (the sim, plus a recorder that must not miss a step)', lo=0),
    Param('precharge', True, "ramp the coil to the plan's starting current before it starts"),
    Param('precharge_voltage_fraction', 0.8, 'pre-charge voltage, fraction of the bus', lo=0.05, hi=1.0),
    Param('latch_confirm_steps', 2, 'contact flag steps that end a transition', unit='steps', lo=1, hi=1000),
    Param('landing_allowance_s', 1.0e-3, "time budgeted for bounce and latch after a plan's end (dwell check)",
          unit='s', lo=0.0, hi=0.1),
    Param('start_enabled', True, 'run valve events from the start'),
    Param('plans.deadband_rpm', 2.0, 're-plan unless the plan used at the speed was made for [speed, speed + '
          'deadband]; the deadband is the larger of this and plans.deadband_frac of the speed (asked for at speed + '
          'deadband/2); a provisional plan there is asked for again (plans.retry_min .. retry_max back-off) until '
          'its exact plan replaces it',
          unit='rpm', lo=0.0),
    Param('plans.deadband_frac', 0.0005, '... or this fraction of it (0.05 %: a plan made for a speed that much '
          'above costs < 1 % more ohmic loss than the exact one, docs/nodes.md)', lo=0.0, hi=1.0),
    Param('plans.request_timeout', 60.0, 'a plan request without answer fails after (wall clock)', unit='s',
          lo=1e-3),
    Param('plans.retry_min', 0.5, 'first retry after a failed request (or a provisional answer)', unit='s',
          lo=1e-3),
    Param('plans.retry_max', 8.0, 'longest retry backoff (doubling from plans.retry_min)', unit='s', lo=1e-3),
    Param('plans.prefetch_rpm', [6000.0], 'speeds to request at start (a covering plan early)', unit='rpm',
          lo=1.0),
    Param('plans.max_samples', 20000, 'a planner answer with more samples per channel is rejected unread '
          '(1 s at 20 kHz; a transition takes a few ms)', unit='samples', lo=3),
    Param('plans.require_digest_match', True, 'reject plans made with another model or without a digest'),
    Param('max_speed_rpm', MAX_SPEED_RPM, 'engine-speed commands above are rejected', unit='rpm', lo=1.0),
    Param('controller_state_decimation', 20, 'publish controller_state every N steps (0 = never)', lo=0),
    Param('diagnostics_period', 1.0, '/diagnostics period (wall clock)', unit='s', lo=1e-3),
    Param('stale_check_period', 0.05, 'stale-state watchdog period (wall clock)', unit='s', lo=1e-3),
    Param('plan_request_period', 0.1, 'planner request timer period (wall clock)', unit='s', lo=1e-3),
), check=_bandwidths_below_nyquist)

# DriverConfig field -> its parameter (the fields of the sections timing/gains/supervisor are
# '<section>.<field>'; dt is 1/control_rate_hz)
CONFIG_PARAMS = {
    'observer_bandwidth_hz': 'observer.bandwidth_hz', 'observer_disturbance': 'observer.disturbance',
    'learning': 'learning.enabled', 'learning_gain': 'learning.gain', 'learning_lead_steps': 'learning.lead_steps',
    'learning_smooth_steps': 'learning.smooth_steps', 'learning_max_current': 'learning.max_current',
    'precharge': 'precharge', 'precharge_voltage_fraction': 'precharge_voltage_fraction',
    'latch_confirm_steps': 'latch_confirm_steps', 'landing_allowance_s': 'landing_allowance_s',
    'start_enabled': 'start_enabled', 'replan_deadband_rpm': 'plans.deadband_rpm',
    'replan_deadband_frac': 'plans.deadband_frac', 'plan_request_timeout': 'plans.request_timeout',
    'plan_retry_min': 'plans.retry_min', 'plan_retry_max': 'plans.retry_max', 'prefetch_rpm': 'plans.prefetch_rpm',
    'require_digest_match': 'plans.require_digest_match', 'max_speed_rpm': 'max_speed_rpm',
    'gas_force_peak': 'exhaust_gas_force_peak',
}
SECTIONS = ('timing', 'gains', 'supervisor')


def default(name: str):
    """A parameter's default (a tuple for lists, as the frozen configs hold them)."""
    d = SCHEMA[name].default
    return tuple(d) if isinstance(d, list) else d


def check_value(name: str, value, where: str):
    """``value`` checked against parameter ``name`` and typed (lists as tuples); ConfigError naming ``where``."""
    v = SCHEMA[name].check(list(value) if isinstance(value, tuple) else value, where)
    return tuple(v) if isinstance(v, list) else v


def check_fields(obj, section: str, error: type[ConfigError] = ConfigError, skip=(), assign=True):
    """Check every field of a frozen config dataclass against ``<section>.<field>``; with ``assign``
    store the typed value (1 -> 1.0, list -> tuple)."""
    for f in dataclasses.fields(obj):
        if f.name in skip:
            continue
        where = f'{type(obj).__name__}.{f.name}'
        try:
            v = check_value(f'{section}.{f.name}', getattr(obj, f.name), where)
        except ConfigError as e:
            raise error(str(e)) from None
        if assign:
            object.__setattr__(obj, f.name, v)


def suite_of(cfg: dict) -> SuiteParams:
    """The engine model of a resolved config: ctamd_model's one rule (model_file, then model.*)."""
    return load_suite(cfg['model_file'], model_overrides(cfg))
