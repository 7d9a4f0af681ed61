"""Every parameter of planner_node: the suite-wide keys and the planner's own, all read-only.

The node reads them once at start-up (a solve in flight, the cache families and
the executor all depend on them): restart it to change one.  From this table
come the ROS declarations (``ros2 param describe``), config/planner.yaml and the
README table (``python -m ctamd_runtime.gen_params``).
"""
from __future__ import annotations

from pathlib import Path

from ctamd_model import SuiteParams, default_model_file, load_suite
from ctamd_runtime.schema import SHARED, ConfigError, Param, Schema, model_overrides

from .config import SAMPLE_RATE_RANGE, ServiceConfig
from .dense_map import MapConfig
from .frontend import FrontEndConfig
from .solvers import METHODS

SPEED = dict(unit='rpm', lo=1.0, hi=1.0e5)


def _check(cfg: dict):
    lo, hi = cfg['min_speed_rpm'], cfg['max_speed_rpm']
    if not lo < hi:
        raise ConfigError(f'min_speed_rpm {lo:g} must be below max_speed_rpm {hi:g}')
    for rpm in cfg['speed_grid_rpm']:
        if not lo <= rpm <= hi:
            raise ConfigError(f'speed_grid_rpm holds {rpm:g}, outside [{lo:g}, {hi:g}] rpm')
    if cfg['map.enabled']:
        mlo, mhi = cfg['map.min_rpm'], cfg['map.max_rpm']
        if not mlo < mhi:
            raise ConfigError(f'map.min_rpm {mlo:g} must be below map.max_rpm {mhi:g}')
        if mlo < lo or mhi > hi:
            raise ConfigError(f'the map [{mlo:g}, {mhi:g}] rpm must lie within [{lo:g}, {hi:g}] rpm '
                              '(min_speed_rpm, max_speed_rpm)')
    rate, (rlo, rhi) = sample_rate(cfg), SAMPLE_RATE_RANGE
    if not rlo <= rate <= rhi:
        name = 'sample_rate_hz' if cfg['sample_rate_hz'] else 'control_rate_hz (sample_rate_hz is 0)'
        raise ConfigError(f'{name} {rate:g} Hz is outside the sample rates [{rlo:g}, {rhi:g}] Hz')


SCHEMA = Schema('planner', (
    SHARED,
    Param('speed_grid_rpm', [1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0],
          'engine speeds solved ahead (both directions) when there is no dense map (map.enabled false, or a '
          'default method other than nelder_mead)', **SPEED),
    Param('map.enabled', True, 'keep a dense plan map of nelder_mead: nodes every map.step_rpm, built at start-up '
          '(presolve), in-between speeds served interpolated at once and polished in the background'),
    Param('map.min_rpm', 500.0, 'lowest map node', **SPEED),
    Param('map.max_rpm', 7000.0, 'highest map node', **SPEED),
    Param('map.step_rpm', 250.0, 'map node spacing (interpolation between nodes stays within 1 % of the exact '
          "plan's loss: docs/nodes.md)", unit='rpm', lo=10.0, hi=1.0e4),
    Param('map.polish', True, 'polish every in-between speed served: a short warm-started Nelder–Mead at that '
          'speed, cached and published on planned_trajectory'),
    Param('map.polish_evaluations', 1500, 'Nelder–Mead evaluation budget of one polish', lo=10, hi=1000000),
    Param('map.refine', True, 'after the nodes, polish every interval midpoint into a node too (the spacing '
          'halved for ~1/4 of the build time)'),
    Param('map.chains', 1, 'continuation chains per direction in the map build. 1: every node warm-starts '
          'from its faster neighbour, so one model gives the same map on every run; more chains use more '
          'solve workers, but where a chain starts from then depends on timing', lo=1, hi=8),
    Param('map.max_polishes', 4, 'polishes queued at once (beyond: the served plan stays until asked again)',
          lo=1, hi=1000),
    Param('map.polish_processes', 1, 'worker processes the polishes run in (0: in the solve threads, where '
          'the Python around the compiled Nelder–Mead competes with the requests for the GIL)', lo=0, hi=8),
    Param('cache_dir', '', "folder of the on-disk plan cache ('' = $XDG_CACHE_HOME/ctamd_planner or "
          '~/.cache/ctamd_planner)'),
    Param('map_file', '', "plan map folder (plan_map's --out) whose plans for this model are installed in the "
          "cache at start-up ('' = none)"),
    Param('method', 'nelder_mead', 'default method of a request that names none', choices=METHODS),
    Param('sample_rate_hz', 20000.0, 'default trajectory sample rate (0 = control_rate_hz)', unit='Hz',
          lo=0.0, hi=SAMPLE_RATE_RANGE[1]),
    Param('hump_velocity', 0.12, 'planned valve speed over the far cogging hump', unit='m/s', lo=0.01, hi=0.29),
    Param('time_margin', 0.005, 'plans meet (1 − margin)·the time limits, so the tracked valve keeps slack '
          '(undisturbed the driver\'s timing error is below 0.1 %; with an unplanned 200 N gas force, '
          'friction and a 10 % cogging mismatch it reached 0.26 %)', lo=0.0, hi=0.19),
    Param('max_evaluations', 15000, 'Nelder–Mead objective evaluation budget per solve', lo=10, hi=1000000),
    Param('presolve', True, 'build the map (or solve the speed grid) in the background at start-up'),
    Param('min_speed_rpm', 100.0, 'lowest engine speed accepted (below: INVALID_REQUEST)', **SPEED),
    Param('max_speed_rpm', 20000.0, 'highest engine speed accepted (above: INVALID_REQUEST)', **SPEED),
    Param('confirm_with_reference', True, 'confirm a Nelder–Mead failure with the reference optimum before '
          'answering INFEASIBLE'),
    Param('fallback_to_reference', True, 'serve the reference plan when Nelder–Mead fails but the reference '
          'succeeds'),
    Param('yardstick', True, 'solve the collocation reference of each newly solved problem (once, cached), so '
          'every served plan carries its reference_gap'),
    Param('reference_time_limit', 60.0, 'wall time limit of one reference solve', unit='s', lo=0.1, hi=3600.0),
    Param('solve_time_limit', 600.0, 'wall time limit of one Nelder–Mead solve', unit='s', lo=0.1, hi=36000.0),
    Param('request_timeout', 300.0, 'longest a request waits for its solve (then SOLVER_FAILED; the solve '
          'goes on)', unit='s', lo=0.1, hi=36000.0),
    Param('solver_threads', 2, 'solve worker threads', lo=1, hi=4),
    Param('executor_threads', 6, 'MultiThreadedExecutor threads (requests waiting on a solve hold one each; '
          '2 stay for cached answers)', lo=3, hi=64),
    Param('publish_depth', 8, 'planned_trajectory history kept per (valve kind, direction) for late joiners',
          lo=8, hi=1000),
    Param('service_queue_depth', 256, 'plan_trajectory request queue (a burst beyond it would be dropped by '
          'DDS; the ROS default is 10)', lo=10, hi=100000),
), check=_check)


def sample_rate(cfg: dict) -> float:
    """The default sample rate: sample_rate_hz, or the suite's control rate when it is 0."""
    return cfg['sample_rate_hz'] or cfg['control_rate_hz']


def service_config(cfg: dict) -> ServiceConfig:
    return ServiceConfig(method=cfg['method'], sample_rate_hz=sample_rate(cfg), hump_velocity=cfg['hump_velocity'],
                         time_margin=cfg['time_margin'],
                         max_evaluations=cfg['max_evaluations'], min_speed_rpm=cfg['min_speed_rpm'],
                         max_speed_rpm=cfg['max_speed_rpm'], confirm_with_reference=cfg['confirm_with_reference'],
                         fallback_to_reference=cfg['fallback_to_reference'],
                         reference_time_limit=cfg['reference_time_limit'], solve_time_limit=cfg['solve_time_limit'],
                         yardstick=cfg['yardstick'])


def front_end_config(cfg: dict) -> FrontEndConfig:
    return FrontEndConfig(executor_threads=cfg['executor_threads'], request_timeout=cfg['request_timeout'],
                          grid=tuple(cfg['speed_grid_rpm']), presolve=cfg['presolve'],
                          polish_processes=cfg['map.polish_processes'])


def map_config(cfg: dict) -> MapConfig | None:
    """The dense map's settings (None: map.enabled false)."""
    if not cfg['map.enabled']:
        return None
    return MapConfig(min_rpm=cfg['map.min_rpm'], max_rpm=cfg['map.max_rpm'], step_rpm=cfg['map.step_rpm'],
                     polish=cfg['map.polish'], polish_evaluations=cfg['map.polish_evaluations'],
                     max_polishes=cfg['map.max_polishes'], refine=cfg['map.refine'],
                     chains=cfg['map.chains'])


def cache_dir(cfg: dict, default: Path) -> Path:
    return Path(cfg['cache_dir']).expanduser() if cfg['cache_dir'] else default


def load_model(cfg: dict) -> tuple[SuiteParams, str]:
    """(the engine model, where it came from): ctamd_model's one rule, model_file ('' = the
    shipped defaults) with the model.* overrides on top."""
    overrides = model_overrides(cfg)
    suite = load_suite(cfg['model_file'], overrides)
    src = cfg['model_file'] or default_model_file() or 'ctamd_model defaults'   # for the log line only
    n = sum(len(v) for v in overrides.values())
    return suite, src + (f' + {n} model.* overrides' if n else '')
