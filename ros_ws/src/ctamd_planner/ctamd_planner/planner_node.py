"""The planner node: thin rclpy wiring around ctamd_planner.service.

    ros2 run ctamd_planner planner_node --ros-args --params-file planner.yaml

Service ``plan_trajectory`` (ctamd_interfaces/srv/PlanTrajectory), topic
``planned_trajectory`` (ctamd_interfaces/msg/ValveTrajectory, RELIABLE +
TRANSIENT_LOCAL, one publisher per (valve kind, direction) so the latest plans
of every pair reach late joiners).  See the package README for parameters.

Threading: a MultiThreadedExecutor runs the service callback in a reentrant
group.  A request answerable from the cache is answered in the callback; a new
solve goes to a small thread pool (SolveScheduler; identical requests share one
Future) and the callback waits on that Future — other executor threads keep
serving meanwhile.  Parameters are read once at start-up (read-only).
"""
from __future__ import annotations

import array
import math
import sys
import threading
import time
import traceback
from concurrent.futures import TimeoutError as FutureTimeout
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

from .cache import PlanCache, default_cache_dir, planner_version
from .errors import PlannerError, SolverFailed, result_code
from .phase_plane import DIRECTIONS, VALVE_KINDS
from .scheduler import SolveScheduler
from .service import PlannerService, PlanRequest, Served, ServiceConfig
from .solvers import METHODS

SUCCESS, INTERNAL_ERROR = result_code(None), result_code(Exception())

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


def _as_array(a) -> array.array:
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return out


class PlannerNode(Node):
    def __init__(self):
        super().__init__('planner')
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
        rate = p['sample_rate_hz'] or p['control_rate_hz']

        self.suite, src = self._load_model(p['model_file'])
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
        self.cache = PlanCache(cache_dir)
        self.svc = PlannerService(self.suite, self.cache, cfg, log=self.get_logger().info)
        self.sched = SolveScheduler(self.svc, workers=int(p['solver_threads']))
        self.executor_threads = int(p['executor_threads'])
        self.request_timeout = p['request_timeout']
        self.grid = sorted(set(p['speed_grid_rpm']))
        self.do_presolve = bool(p['presolve'])

        self._waiting = 0
        self._waiting_lock = threading.Lock()
        self._active = 0                     # service callbacks running (shutdown waits for them)
        self._active_lock = threading.Lock()
        self._last_published: dict[tuple, tuple] = {}
        self._publish_lock = threading.Lock()
        self.stats = {'requests': 0, 'errors': 0, 'from_cache': 0, 'solved': 0, 'shared': 0}

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(p['publish_depth']),
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        # one publisher (and so one history) per (kind, direction): a burst of one pair never
        # pushes the latest plan of another out of what late joiners receive
        self.pubs = {(k, d): self.create_publisher(ValveTrajectory, 'planned_trajectory', qos)
                     for k in VALVE_KINDS for d in DIRECTIONS}
        self.cbg = ReentrantCallbackGroup()
        # services default to KEEP_LAST 10: a burst of requests would lose all but ~10
        srv_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(p['service_queue_depth']),
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.srv = self.create_service(PlanTrajectory, 'plan_trajectory', self._on_request, qos_profile=srv_qos,
                                       callback_group=self.cbg)
        self._presolve_thread = None
        if self.cache.errors:
            self.get_logger().warning(f'{len(self.cache.errors)} unreadable cache entries ignored')
        self.get_logger().info(
            f'planner ready: model {src} (digest {self.suite.digest()}), planner {planner_version()}, '
            f'method {cfg.method}, {rate:g} Hz, NM budget {cfg.max_evaluations}, cache {cache_dir}, '
            f'grid {[f"{r:g}" for r in self.grid]} rpm, presolve {self.do_presolve}')

    # -- set-up ------------------------------------------------------------------------
    def _load_model(self, model_file: str):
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

    def start(self):
        if self.do_presolve and self.grid:
            self._presolve_thread = threading.Thread(target=self._presolve, name='planner-presolve', daemon=True)
            self._presolve_thread.start()

    def _presolve(self):
        log = self.get_logger()
        t0 = time.monotonic()
        try:
            jobs = self.svc.grid_jobs(self.grid)
        except PlannerError as e:
            log.error(f'presolve: {e}')
            return
        n, ok = len(jobs), 0
        log.info(f'presolve: {n} plans ({len(self.grid)} speeds x {len(DIRECTIONS)} directions, method '
                 f'{self.svc.cfg.method})')
        for i, job in enumerate(jobs, 1):
            if self.sched.cancel.is_set():
                return
            t1 = time.monotonic()
            try:
                s = self.svc.lookup(job)
                cached = s is not None
                if s is None:
                    fut, _ = self.sched.submit(job)
                    s = fut.result()
                m = s.plan.metrics()
                ok += 1
                log.info(f'presolve {i}/{n}: {job.direction} @ {job.rpm:g} rpm: {m["ohmic_loss"]:.4g} J, '
                         f'5-95 % {m["t_5_95"] * 1e3:.3f} ms ({s.method}, '
                         f'{"cached" if cached else f"{time.monotonic() - t1:.1f} s"})')
            except PlannerError as e:
                if self.sched.cancel.is_set():
                    return
                log.warning(f'presolve {i}/{n}: {job.direction} @ {job.rpm:g} rpm: code {e.code}: {e}')
            except Exception as e:  # noqa: BLE001 - the presolve never takes the node down
                log.error(f'presolve {i}/{n}: {type(e).__name__}: {e}')
        log.info(f'presolve done: {ok}/{n} plans in {time.monotonic() - t0:.1f} s')

    # -- the service -----------------------------------------------------------------
    def _on_request(self, req, resp):
        with self._active_lock:
            self._active += 1
        try:
            return self._answer(req, resp)
        finally:
            with self._active_lock:
                self._active -= 1

    def _answer(self, req, resp):
        t0 = time.monotonic()
        self.stats['requests'] += 1
        try:
            served = self._handle(req)
            self._fill(resp, served)
            resp.code, resp.message, resp.from_cache = SUCCESS, served.message, served.from_cache
            self.stats['from_cache' if served.from_cache else 'solved'] += 1
            try:
                self._publish(served)
            except Exception as e:  # noqa: BLE001 - a publish failure must not lose the answer
                self.get_logger().error(f'publish failed: {type(e).__name__}: {e}')
            self.get_logger().info(f'{served.message} [{1e3 * (time.monotonic() - t0):.1f} ms]')
        except PlannerError as e:
            self.stats['errors'] += 1
            resp.code, resp.message = int(e.code), str(e)
            self.get_logger().warning(f'request {_describe(req)} -> code {e.code}: {e}',
                                      throttle_duration_sec=1.0)
        except Exception as e:  # noqa: BLE001 - never let a callback take the node down
            self.stats['errors'] += 1
            resp.code, resp.message = INTERNAL_ERROR, f'internal error: {type(e).__name__}: {e}'
            self.get_logger().error(f'request {_describe(req)}: {traceback.format_exc()}')
        if resp.code != SUCCESS:
            resp.from_cache = False
            resp.trajectory = ValveTrajectory()
        return resp

    def _handle(self, req) -> Served:
        job = self.svc.resolve(PlanRequest.from_fields(req))
        solved = self.svc.lookup(job)
        if solved is None:
            with self._waiting_lock:
                if self._waiting >= self.executor_threads - 2:
                    # keep threads free for cached answers; the solve (if started) goes on
                    raise SolverFailed(f'planner busy: {self._waiting} requests already wait on solves; '
                                       'ask again later')
                self._waiting += 1
            try:
                fut, shared = self.sched.submit(job)
                if shared:
                    self.stats['shared'] += 1
                try:
                    solved = fut.result(timeout=self.request_timeout)
                except FutureTimeout:
                    raise SolverFailed(f'still solving after {self.request_timeout:g} s (the solve goes on; '
                                       'ask again later)') from None
            finally:
                with self._waiting_lock:
                    self._waiting -= 1
        return self.svc.serve(job, solved)

    def _fill(self, resp, served: Served):
        tr = resp.trajectory
        self._fill_trajectory(tr, served)

    def _fill_trajectory(self, tr: ValveTrajectory, served: Served):
        job, s, m = served.job, served.samples, served.metrics
        tr.header.stamp = self.get_clock().now().to_msg()
        tr.valve_kind, tr.direction, tr.method = job.valve_kind, job.direction, served.solved.method
        tr.topology = job.problem.suite.drive.topology
        tr.engine_speed_rpm = float(job.rpm)
        tr.params_digest = job.problem.suite.digest()
        tr.sample_period = float(s['sample_period'])
        for k in ('time', 'theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage'):
            setattr(tr, k, _as_array(s[k]))
        mt = tr.metrics
        for k in ('ohmic_loss', 'supply_energy', 't_5_95', 'duration', 'landing_velocity', 'peak_current',
                  'peak_voltage', 'solve_wall_time', 'reference_gap', 't_5_95_limit', 'duration_limit'):
            setattr(mt, k, float(m[k]))
        mt.current_sign = int(m['current_sign'])
        mt.switches_needed = int(m['switches_needed'])
        mt.evaluations = max(0, min(int(m['evaluations']), 2 ** 32 - 1))

    def _publish(self, served: Served):
        job = served.job
        pair = (job.valve_kind, job.direction)
        ident = (job.key, job.rate, served.solved.method, job.valve_kind)
        with self._publish_lock:
            if self._last_published.get(pair) == ident:
                return                       # the same plan again: already the latest of this pair
            self._last_published[pair] = ident
        msg = ValveTrajectory()
        self._fill_trajectory(msg, served)
        self.pubs[pair].publish(msg)

    def close(self):
        """Stop solves without waiting for them (they stop at their next evaluation)."""
        self.sched.shutdown()

    def wait_idle(self, timeout: float) -> bool:
        """Wait until no service callback runs (waiting ones return once their solve is cancelled)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._active_lock:
                if self._active == 0:
                    return True
            time.sleep(0.01)
        return False


def _describe(req) -> str:
    try:
        return f'{req.method or "default"} {req.valve_kind!r}/{req.direction!r} @ {req.engine_speed_rpm:g} rpm'
    except Exception:  # noqa: BLE001
        return '?'


GIL_SWITCH_INTERVAL_S = 5e-4


def _make_node() -> PlannerNode:
    # Solves run in threads beside the executor.  With CPython's default 5 ms GIL
    # switch interval a solve starved the executor's thread: a cached request
    # waited up to 0.5 s behind a 0.6 s solve.  At 0.5 ms it answers in 13-52 ms.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    node = PlannerNode()
    node.start()
    return node


def _on_exit(node: PlannerNode):
    # rclpy 7.1.6's Executor.shutdown does not wait for running callbacks: destroying the
    # node under a callback still sending its response can crash, so wait for them here
    node.wait_idle(3.0)


def main(args=None):
    return run_node(_make_node, name='planner', args=args, config_errors=(ValueError, ParameterError),
                    make_executor=lambda node: MultiThreadedExecutor(num_threads=node.executor_threads),
                    on_stop=PlannerNode.close, on_exit=_on_exit)

if __name__ == '__main__':
    sys.exit(main())
