"""The planner node: rclpy wiring around the PlannerFrontEnd (frontend.py).

    ros2 run ctamd_planner planner --ros-args --params-file planner.yaml

Service ``~/plan_trajectory`` (/planner/plan_trajectory) (ctamd_interfaces/srv/PlanTrajectory), topic
``planned_trajectory`` (ctamd_interfaces/msg/ValveTrajectory, RELIABLE +
TRANSIENT_LOCAL, one publisher per (valve kind, direction) so the latest plans
of every pair reach late joiners).  See the package README for parameters.

Threading: a MultiThreadedExecutor runs the service callback in a reentrant
group; the front end answers cached requests in the callback and waits on a
solve in the SolveScheduler's pool otherwise, while other executor threads keep
serving.  Parameters (parameters.py) are read once at start-up (read-only).
"""
from __future__ import annotations

import sys

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ctamd_interfaces.msg import ValveTrajectory
from ctamd_interfaces.srv import PlanTrajectory
from ctamd_model import ParameterError
from ctamd_runtime.run import declare_schema, run_node

from . import converters, map_file, parameters
from .cache import PlanCache, default_cache_dir, planner_version
from .frontend import PlannerFrontEnd
from .phase_plane import DIRECTIONS, VALVE_KINDS
from .scheduler import SolveScheduler
from .service import PlannerService


class PlannerNode(Node):
    def __init__(self):
        super().__init__('planner')
        p = declare_schema(self, parameters.SCHEMA)
        log = self.get_logger()
        suite, src = parameters.load_model(p)
        cfg, fe = parameters.service_config(p), parameters.front_end_config(p)
        cache_dir = parameters.cache_dir(p, default_cache_dir())
        cache = PlanCache(cache_dir)
        svc = PlannerService(suite, cache, cfg, log=log.info)
        if p['map_file']:   # before the presolve starts: the map's plans are cache hits (MapFileError: exit 2)
            log.info(map_file.install_file(p['map_file'], svc).summary(p['map_file']))
        self.core = PlannerFrontEnd(svc, SolveScheduler(svc, workers=p['solver_threads']), fe, log,
                                    publish=self._publish, to_request=converters.plan_request)
        self.executor_threads = fe.executor_threads

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=p['publish_depth'],
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        # one publisher (and so one history) per (kind, direction): a burst of one pair never
        # pushes the latest plan of another out of what late joiners receive
        self.pubs = {(k, d): self.create_publisher(ValveTrajectory, 'planned_trajectory', qos)
                     for k in VALVE_KINDS for d in DIRECTIONS}
        # services default to KEEP_LAST 10: a burst of requests would lose all but ~10
        srv_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=p['service_queue_depth'],
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.srv = self.create_service(PlanTrajectory, '~/plan_trajectory', self._on_request, qos_profile=srv_qos,
                                       callback_group=ReentrantCallbackGroup())
        if cache.errors:
            log.warning(f'{len(cache.errors)} unreadable cache entries ignored')
        log.info(f'planner ready: model {src} (digest {suite.digest()}), planner {planner_version()}, '
                 f'method {cfg.method}, {cfg.sample_rate_hz:g} Hz, NM budget {cfg.max_evaluations}, '
                 f'cache {cache_dir}, grid {[f"{r:g}" for r in self.core.grid]} rpm, presolve {fe.presolve}')

    def _now(self):
        return self.get_clock().now().to_msg()

    def _on_request(self, req, resp):
        answer = self.core.answer(req, fill=lambda served: converters.fill_trajectory(resp.trajectory, served,
                                                                                     self._now()))
        return converters.fill_response(resp, answer)

    def _publish(self, pair, served):
        self.pubs[pair].publish(converters.trajectory_msg(served, self._now()))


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
