"""Stand-in planner process for the driver node tests, used only while
ctamd_planner has no planner_node: serves plan_trajectory from the planner
core (phase plane + Nelder–Mead), solving in a worker thread so the executor
never blocks, with a disk cache (CTAMD_DRIVER_PLAN_CACHE) shared with the
core tests.

    python standin_planner.py
"""
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node

from ctamd_interfaces.srv import PlanTrajectory
from ctamd_model import SuiteParams

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'ctamd_driver' / 'test'))
from conftest import solve_plan  # noqa: E402


class StandinPlanner(Node):
    def __init__(self):
        super().__init__('planner')
        self.suite = SuiteParams()
        self.cache = os.environ.get('CTAMD_DRIVER_PLAN_CACHE', '')
        self.lock = threading.Lock()
        self.create_service(PlanTrajectory, 'plan_trajectory', self.on_req, callback_group=ReentrantCallbackGroup())

    def on_req(self, req, resp):
        try:
            with self.lock:
                p = solve_plan(self.suite, req.engine_speed_rpm, req.direction, 'intake',
                               dt=1.0 / (req.sample_rate_hz or 20000.0), cache_dir=self.cache or None)
        except Exception as e:  # noqa: BLE001
            resp.code, resp.message = PlanTrajectory.Response.SOLVER_FAILED, str(e)
            return resp
        tr = resp.trajectory
        tr.valve_kind, tr.direction, tr.method = req.valve_kind, req.direction, p.method
        tr.topology, tr.engine_speed_rpm, tr.params_digest = p.topology, p.engine_speed_rpm, p.params_digest
        tr.sample_period = float(p.time[1] - p.time[0])
        for k in ('time', 'theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage'):
            setattr(tr, k, getattr(p, k).tolist())
        tr.metrics.ohmic_loss = float(p.ohmic_loss)
        resp.code = PlanTrajectory.Response.SUCCESS
        return resp


def main():
    rclpy.init()
    node = None
    try:
        node = StandinPlanner()
        ex = MultiThreadedExecutor(num_threads=2)
        ex.add_node(node)
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
