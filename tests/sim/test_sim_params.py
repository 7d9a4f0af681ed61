"""The sim node's parameters through the real ROS services: describe, read-only, live, bad values.

What ``ros2 param describe`` and ``ros2 param set`` see: every parameter has the
type, range and read-only flag of ctamd_sim.parameters.SCHEMA; a read-only or
out-of-range set fails with a reason; the live decimations take effect at once;
a bad value at start-up exits 2 with one line.
"""
from __future__ import annotations

import time

import pytest

from ctamd_testing.process import NodeProcess, node_command, ros_env  # noqa: E402
from ctamd_testing.ros import spin_until  # noqa: E402

pytest.importorskip('rclpy')
pytest.importorskip('ctamd_interfaces.msg')

import rclpy  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import DescribeParameters, SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from ctamd_interfaces.msg import EngineState  # noqa: E402
from ctamd_sim.parameters import SCHEMA  # noqa: E402
from ctamd_sim.sim_node import LOCKSTEP_QOS, VIEWER_QOS  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

STARTUP_TIMEOUT = 60.0
TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
         'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING,
         'int[]': ParameterType.PARAMETER_INTEGER_ARRAY, 'float[]': ParameterType.PARAMETER_DOUBLE_ARRAY,
         'str[]': ParameterType.PARAMETER_STRING_ARRAY}


def start_sim(tmp_path, domain, params):
    cmd = node_command('ctamd_sim', 'sim')
    args = [a for kv in params for a in ('-p', kv)]
    return NodeProcess(cmd, ros_env(domain), tmp_path / 'sim.log', args).start()


class ParamClient:
    def __init__(self, ctx):
        self.node = rclpy.create_node('param_client', context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.describe_cli = self.node.create_client(DescribeParameters, '/sim/describe_parameters')
        self.set_cli = self.node.create_client(SetParameters, '/sim/set_parameters')
        self.counts = {'joint_states': 0, 'engine_state': 0}
        self.node.create_subscription(JointState, 'joint_states', lambda _m: self._count('joint_states'), VIEWER_QOS)
        self.node.create_subscription(EngineState, 'engine/state', lambda _m: self._count('engine_state'),
                                      LOCKSTEP_QOS)

    def _count(self, key):
        self.counts[key] += 1

    def call(self, cli, req):
        assert cli.wait_for_service(timeout_sec=STARTUP_TIMEOUT)
        fut = cli.call_async(req)
        assert spin_until(self.ex, fut.done, 30.0)
        return fut.result()

    def set_int(self, name, value):
        msg = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value))
        return self.call(self.set_cli, SetParameters.Request(parameters=[msg])).results[0]

    def set_str(self, name, value):
        msg = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))
        return self.call(self.set_cli, SetParameters.Request(parameters=[msg])).results[0]

    def grows(self, key, seconds=1.0) -> bool:
        spin_until(self.ex, lambda: False, 0.3)      # drain what was in flight
        before = self.counts[key]
        spin_until(self.ex, lambda: False, seconds)
        return self.counts[key] > before

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def test_describe_set_and_live_parameters(tmp_path, ros_domain, rclpy_context):
    sim = start_sim(tmp_path, ros_domain, ['mode:=free_run', 'valves.names:=[cyl1_intake_a]'])
    cli = ParamClient(rclpy_context)
    try:
        got = {d.name: d for d in cli.call(cli.describe_cli, DescribeParameters.Request(
            names=[p.name for p in SCHEMA])).descriptors}
        assert set(got) == {p.name for p in SCHEMA}, sim.log()[-2000:]
        for p in SCHEMA:
            d = got[p.name]
            assert (d.type, d.read_only) == (TYPES[p.type_name], not p.live), p.name
            rng = d.floating_point_range if p.scalar_type is float else d.integer_range
            if not p.is_list and p.lo is not None:
                assert rng[0].from_value == p.lo and rng[0].to_value == p.hi, p.name
        assert got['mode'].additional_constraints == 'one of: lock_step, free_run'
        assert got['crank.rate_limit'].description.endswith('[rpm/s]')

        r = cli.set_str('mode', 'lock_step')
        assert not r.successful and 'read-only' in r.reason
        r = cli.set_int('substeps', 8)
        assert not r.successful and 'read-only' in r.reason
        r = cli.set_int('joint_states_every', -1)
        assert not r.successful and 'out of range' in r.reason

        # free_run publishes every tick; the live decimations switch the topics off at once
        assert spin_until(cli.ex, lambda: min(cli.counts.values()) > 0, STARTUP_TIMEOUT), sim.log()[-2000:]
        assert cli.set_int('engine_state_every', 0).successful
        assert not cli.grows('engine_state')
        assert cli.grows('joint_states')
        assert cli.set_int('joint_states_every', 0).successful
        assert not cli.grows('joint_states')
        assert cli.set_int('engine_state_every', 1).successful
        assert cli.grows('engine_state')
        assert sim.alive()
    finally:
        cli.close()
        rc = sim.stop()
    assert rc == 0, sim.log()[-2000:]


@pytest.mark.parametrize('param, message', [
    ('substeps:=0', 'substeps'),
    ('mode:=fast', "sim config mode: must be one of ('lock_step', 'free_run'), got 'fast'"),
    ('gas.window_end_deg:=10.0', 'sim config: gas.window_end_deg must exceed gas.window_start_deg'),
])
def test_a_bad_value_at_start_up_exits_2_with_one_line(tmp_path, ros_domain, param, message):
    sim = start_sim(tmp_path, ros_domain, [param])
    deadline = time.monotonic() + STARTUP_TIMEOUT
    while sim.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    rc = sim.stop()
    log = sim.log()
    assert rc == 2, log[-2000:]
    errors = [ln for ln in log.splitlines() if 'configuration error' in ln]
    assert len(errors) == 1 and message in errors[0], log[-2000:]
    assert 'Traceback' not in log
