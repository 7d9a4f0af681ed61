"""The rclpy harness of the tests and benchmarks: one node on its own Context and executor.

    with RosHarness('planner_test_client', domain) as ros:
        cli = ros.client(PlanTrajectory, 'plan_trajectory')
        assert ros.wait_for_service(cli, 30.0)
        resp = ros.call(cli, request, timeout=120.0)
        states = ros.collect(EngineState, 'engine/state', qos)
        assert ros.spin_until(lambda: len(states) > 10, 30.0, alive=[sim])

Readiness is a ROS signal: a service that answers, a topic's first message,
a /diagnostics key (:meth:`RosHarness.diagnostics`), never a log line or a sleep.
Everything is spun from the calling thread with ``spin_once`` (no
spin_until_future_complete, no background threads), so a test owns its timing.
"""
from __future__ import annotations

import os
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor

from ctamd_runtime.network import isolate

from . import diagnostics as _diag

isolate(os.environ)   # the network rule for this process's nodes too


def spin_until(executor, predicate, timeout: float, step: float = 0.05) -> bool:
    """spin_once until predicate() is true or timeout (wall s) passes; returns predicate()."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return predicate()


class RosHarness:
    """A test's own node.  ``domain_id``: init a new Context there (None: ROS_DOMAIN_ID);
    ``context``: use an initialised one instead (it is not shut down on close)."""

    def __init__(self, name: str = 'ctamd_test', domain_id: int | None = None, *, context=None, **node_kwargs):
        self._own_context = context is None
        if context is None:
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=domain_id)
        self.context = context
        try:
            self.node = rclpy.create_node(name, context=context, **node_kwargs)
            self.executor = SingleThreadedExecutor(context=context)
            self.executor.add_node(self.node)
        except BaseException:
            if self._own_context:
                rclpy.try_shutdown(context=context)
            raise

    # -- spinning ------------------------------------------------------------------------
    def spin(self, seconds: float, step: float = 0.02) -> None:
        """Spin for ``seconds`` of wall time (for checks that something does *not* happen)."""
        spin_until(self.executor, lambda: False, seconds, step)

    def spin_until(self, predicate, timeout: float, step: float = 0.02, *, alive=()) -> bool:
        """spin_once until predicate() holds; AssertionError (with its log tail) if one of
        the ``alive`` processes (NodeProcess) exits meanwhile."""
        def done():
            for p in alive:
                assert p.alive(), f'{p.name} exited with code {p.poll()}:\n{p.log()[-3000:]}'
            return predicate()
        return spin_until(self.executor, done, timeout, step)

    # -- endpoints -----------------------------------------------------------------------
    def publisher(self, msg_type, topic: str, qos=10):
        return self.node.create_publisher(msg_type, topic, qos)

    def subscribe(self, msg_type, topic: str, callback, qos=10):
        return self.node.create_subscription(msg_type, topic, callback, qos)

    def collect(self, msg_type, topic: str, qos=10) -> list:
        """Every message of ``topic`` from now on, in arrival order (the list fills while spinning)."""
        got: list = []
        self.subscribe(msg_type, topic, got.append, qos)
        return got

    def diagnostics(self, qos=10) -> dict[str, dict]:
        """The latest /diagnostics fields per status name (ctamd_testing.diagnostics.fields),
        updated in place while spinning."""
        latest: dict[str, dict] = {}
        from diagnostic_msgs.msg import DiagnosticArray

        def on_diag(msg):
            for st in msg.status:
                latest[st.name] = _diag.fields(st)
        self.subscribe(DiagnosticArray, '/diagnostics', on_diag, qos)
        return latest

    def client(self, srv_type, name: str, qos=None):
        return self.node.create_client(srv_type, name, **({'qos_profile': qos} if qos is not None else {}))

    def wait_for_service(self, client, timeout: float = 30.0) -> bool:
        return self.spin_until(client.service_is_ready, timeout, 0.1)

    def send(self, client, request):
        """call_async; spin (spin_until) for the Future."""
        return client.call_async(request)

    def call(self, client, request, timeout: float = 30.0, attempts: int = 1):
        """A service call: wait for the service, send, spin for the answer (AssertionError if none).

        ``attempts`` > 1 re-sends an idempotent request (e.g. describe_parameters) when no answer
        came within timeout/attempts: right after discovery the server may answer before its
        response writer has matched this client's reader, and DDS then drops that answer."""
        assert self.wait_for_service(client, timeout), f'service {client.srv_name} not available'
        for _ in range(max(1, attempts)):
            fut = self.send(client, request)
            if self.spin_until(fut.done, timeout / max(1, attempts)):
                return fut.result()
            client.remove_pending_request(fut)
        raise AssertionError(f'no answer from {client.srv_name} within {timeout} s ({attempts} attempts)')

    # -- life cycle ----------------------------------------------------------------------
    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            if self._own_context:
                rclpy.try_shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
