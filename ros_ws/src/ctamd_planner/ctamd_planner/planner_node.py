"""The planner node: rclpy wiring around the PlannerFrontEnd (frontend.py).

    ros2 run ctamd_planner planner_node --ros-args --params-file planner.yaml

Service ``plan_trajectory`` (ctamd_interfaces/srv/PlanTrajectory), topic
``planned_trajectory`` (ctamd_interfaces/msg/ValveTrajectory, RELIABLE +
TRANSIENT_LOCAL, one publisher per (valve kind, direction) so the latest plans
of every pair reach late joiners).  See the package README for parameters.

Threading: a MultiThreadedExecutor runs the service callback in a reentrant
group; the front end answers cached requests in the callback and waits on a
solve in the SolveScheduler's pool otherwise, while other executor threads keep
serving.  Parameters are read once at start-up (read-only).
"""
from __future__ import annotations

import array
import math
import sys
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ctamd_interfaces.msg import ValveTrajectory
from ctamd_interfaces.srv import PlanTrajectory
from ctamd_model import ParameterError, SuiteParams
from ctamd_runtime.run import run_node

from . import converters
from .cache import PlanCache, default_cache_dir, planner_version
from .frontend import FrontEndConfig, PlannerFrontEnd
from .phase_plane import DIRECTIONS, VALVE_KINDS
from .scheduler import SolveScheduler
from .service import PlannerService, ServiceConfig
from .solvers import METHODS

_D, _I, _S, _B, _DA = (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER,
                       ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_BOOL,
                       ParameterType.PARAMETER_DOUBLE_ARRAY)

# name, default, type, description, range (lo, hi) or None
PARAMETERS = (
    ('model_file', '', _S, "actuator/drive/limits YAML; a ROS params file works (its /** model section); "
                           "'' = ctamd_model's config/actuator.yaml", None),
    ('speed_grid_rpm', [1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0], _DA,
     'engine speeds solved ahead (both directions) and kept in the cache, rpm', None),
    ('cache_dir', '', _S, "folder of the on-disk plan cache ('' = $XDG_CACHE_HOME/ctamd_planner or "
                          "~/.cache/ctamd_planner)", None),
    ('method', 'nelder_mead', _S, 'default method: nelder_mead | reference | baseline', None),
    ('sample_rate_hz', 20000.0, _D, 'default trajectory sample rate, Hz (0 = control_rate_hz)', (0.0, 1.0e6)),
    ('control_rate_hz', 20000.0, _D, "the driver's control rate (the suite's shared /** section), Hz; "
                                     'used when sample_rate_hz is 0', (1.0e3, 1.0e6)),
    ('hump_velocity', 0.12, _D, 'planned valve speed over the far cogging hump, m/s', (0.01, 0.29)),
    ('max_evaluations', 15000, _I, 'Nelder–Mead objective evaluation budget per solve', (10, 1000000)),
    ('presolve', True, _B, 'solve the speed grid in the background at start-up', None),
    ('min_speed_rpm', 100.0, _D, 'lowest engine speed accepted (below: INVALID_REQUEST), rpm', (1.0, 1.0e5)),
    ('max_speed_rpm', 20000.0, _D, 'highest engine speed accepted (above: INVALID_REQUEST), rpm', (1.0, 1.0e5)),
    ('confirm_with_reference', True, _B, 'confirm a Nelder–Mead failure with the reference optimum before '
                                         'answering INFEASIBLE', None),
    ('fallback_to_reference', True, _B, 'serve the reference plan when Nelder–Mead fails but the reference '
                                        'succeeds', None),
    ('reference_time_limit', 60.0, _D, 'wall time limit of one reference solve, s', (0.1, 3600.0)),
    ('solve_time_limit', 600.0, _D, 'wall time limit of one Nelder–Mead solve, s', (0.1, 36000.0)),
    ('request_timeout', 300.0, _D, 'longest a request waits for its solve (the solve continues), s',
     (0.1, 36000.0)),
    ('solver_threads', 2, _I, 'solve worker threads', (1, 4)),
    ('executor_threads', 6, _I, 'MultiThreadedExecutor threads (requests waiting on a solve hold one each)',
     (3, 64)),
    ('publish_depth', 8, _I, 'planned_trajectory history kept per (valve kind, direction) for late joiners',
     (8, 1000)),
    ('service_queue_depth', 256, _I, 'plan_trajectory request queue (a burst beyond it would be dropped by DDS; '
                                     'the ROS default is 10)', (10, 100000)),
)


def _descriptor(name, ptype, desc, rng):
    d = ParameterDescriptor(name=name, type=ptype, description=desc, read_only=True)
    if rng is not None and ptype == _D:
        d.floating_point_range = [FloatingPointRange(from_value=float(rng[0]), to_value=float(rng[1]), step=0.0)]
    elif rng is not None and ptype == _I:
        d.integer_range = [IntegerRange(from_value=int(rng[0]), to_value=int(rng[1]), step=1)]
    if ptype in (_D, _DA):
        d.dynamic_typing = True      # accept 20000 as well as 20000.0 from a YAML file or -p
    return d


def _floats(name, v):
    vals = list(v) if isinstance(v, (list, tuple, array.array, np.ndarray)) else [v]
    out = []
    for x in vals:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ValueError(f'parameter {name} must hold finite numbers, got {v!r}')
        out.append(float(x))
    return out


class PlannerNode(Node):
    def __init__(self):
        super().__init__('planner')
        p = self._read_parameters()
        log = self.get_logger()
        suite, src = _load_model(p['model_file'])
        rate = p['sample_rate_hz'] or p['control_rate_hz']
        cfg = ServiceConfig(method=p['method'], sample_rate_hz=rate, hump_velocity=p['hump_velocity'],
                            max_evaluations=int(p['max_evaluations']), min_speed_rpm=p['min_speed_rpm'],
                            max_speed_rpm=p['max_speed_rpm'], confirm_with_reference=bool(p['confirm_with_reference']),
                            fallback_to_reference=bool(p['fallback_to_reference']),
                            reference_time_limit=p['reference_time_limit'], solve_time_limit=p['solve_time_limit'])
        for rpm in p['speed_grid_rpm']:
            if not cfg.min_speed_rpm <= rpm <= cfg.max_speed_rpm:
                raise ValueError(f'speed_grid_rpm holds {rpm:g}, outside [{cfg.min_speed_rpm:g}, '
                                 f'{cfg.max_speed_rpm:g}] rpm')
        cache_dir = Path(p['cache_dir']).expanduser() if p['cache_dir'] else default_cache_dir()
        cache = PlanCache(cache_dir)
        svc = PlannerService(suite, cache, cfg, log=log.info)
        fe = FrontEndConfig(executor_threads=int(p['executor_threads']), request_timeout=p['request_timeout'],
                            grid=tuple(p['speed_grid_rpm']), presolve=bool(p['presolve']))
        self.core = PlannerFrontEnd(svc, SolveScheduler(svc, workers=int(p['solver_threads'])), fe, log,
                                    publish=self._publish, to_request=converters.plan_request)
        self.executor_threads = fe.executor_threads

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(p['publish_depth']),
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        # one publisher (and so one history) per (kind, direction): a burst of one pair never
        # pushes the latest plan of another out of what late joiners receive
        self.pubs = {(k, d): self.create_publisher(ValveTrajectory, 'planned_trajectory', qos)
                     for k in VALVE_KINDS for d in DIRECTIONS}
        # services default to KEEP_LAST 10: a burst of requests would lose all but ~10
        srv_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(p['service_queue_depth']),
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.srv = self.create_service(PlanTrajectory, 'plan_trajectory', self._on_request, qos_profile=srv_qos,
                                       callback_group=ReentrantCallbackGroup())
        if cache.errors:
            log.warning(f'{len(cache.errors)} unreadable cache entries ignored')
        log.info(f'planner ready: model {src} (digest {suite.digest()}), planner {planner_version()}, '
                 f'method {cfg.method}, {rate:g} Hz, NM budget {cfg.max_evaluations}, cache {cache_dir}, '
                 f'grid {[f"{r:g}" for r in self.core.grid]} rpm, presolve {fe.presolve}')

    def _read_parameters(self) -> dict:
        for name, default, ptype, desc, rng in PARAMETERS:
            self.declare_parameter(name, default, _descriptor(name, ptype, desc, rng))
        p = {name: self.get_parameter(name).value for name, *_ in PARAMETERS}
        for name, default, ptype, desc, rng in PARAMETERS:
            if ptype == _D:
                v = _floats(name, p[name])[0]
                if rng is not None and not rng[0] <= v <= rng[1] and not (name == 'sample_rate_hz' and v == 0):
                    raise ValueError(f'parameter {name}={v:g} is out of range [{rng[0]:g}, {rng[1]:g}]')
                p[name] = v
        p['speed_grid_rpm'] = _floats('speed_grid_rpm', p['speed_grid_rpm'])
        if p['method'] not in METHODS:
            raise ValueError(f"parameter method must be one of {METHODS}, got {p['method']!r}")
        return p

    def _now(self):
        return self.get_clock().now().to_msg()

    def _on_request(self, req, resp):
        answer = self.core.answer(req, fill=lambda served: converters.fill_trajectory(resp.trajectory, served,
                                                                                     self._now()))
        return converters.fill_response(resp, answer)

    def _publish(self, pair, served):
        self.pubs[pair].publish(converters.trajectory_msg(served, self._now()))


def _load_model(model_file: str):
    if model_file:
        return SuiteParams.from_yaml(Path(model_file).expanduser()), model_file
    try:
        from ament_index_python.packages import get_package_share_directory
        path = Path(get_package_share_directory('ctamd_model')) / 'config' / 'actuator.yaml'
        if path.is_file():
            return SuiteParams.from_yaml(path), str(path)
    except Exception:  # noqa: BLE001 - no ament index: fall back to the built-in defaults
        pass
    return SuiteParams(), 'ctamd_model defaults'


GIL_SWITCH_INTERVAL_S = 5e-4


def _make_node() -> PlannerNode:
    # Solves run in threads beside the executor.  With CPython's default 5 ms GIL
    # switch interval a solve starved the executor's thread: a cached request
    # waited up to 0.5 s behind a 0.6 s solve.  At 0.5 ms it answers in 13-52 ms.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    node = PlannerNode()
    node.core.start()
    return node


def _on_exit(node: PlannerNode):
    # rclpy 7.1.6's Executor.shutdown does not wait for running callbacks: destroying the
    # node under a callback still sending its response can crash, so wait for them here
    node.core.wait_idle(3.0)


def main(args=None):
    return run_node(_make_node, name='planner', args=args, config_errors=(ValueError, ParameterError),
                    make_executor=lambda node: MultiThreadedExecutor(num_threads=node.executor_threads),
                    on_stop=lambda node: node.core.close(), on_exit=_on_exit)

if __name__ == '__main__':
    sys.exit(main())
