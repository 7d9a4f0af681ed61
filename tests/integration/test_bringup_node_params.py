"""The recorder's and speed_profile's parameters through the real ROS services.

``ros2 param describe`` shows each one's type, range and read-only flag from
ctamd_bringup.parameters; the recorder's clock cannot be switched mid-run
(issue 12 item 20); a bad value at start-up exits 2 with one line.
"""
from __future__ import annotations

import os
import time

import pytest

from ctamd_testing.process import NodeProcess, node_command, ros_env  # noqa: E402
from ctamd_testing.ros import spin_until  # noqa: E402

import rclpy  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import DescribeParameters, SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from ctamd_bringup.parameters import RECORDER, SPEED_PROFILE  # noqa: E402

TIMEOUT = 60.0
TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
         'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING,
         'str[]': ParameterType.PARAMETER_STRING_ARRAY}


def start(tmp_path, executable, params):
    module = {'recorder': 'ctamd_bringup.recorder_node', 'speed_profile': 'ctamd_bringup.profile_node'}
    cmd = node_command('ctamd_bringup', executable, module[executable])
    args = [a for kv in params for a in ('-p', kv)]
    return NodeProcess(cmd, ros_env(int(os.environ['ROS_DOMAIN_ID'])), tmp_path / f'{executable}.log',
                       args).start()


def call(ex, cli, req):
    assert cli.wait_for_service(timeout_sec=TIMEOUT)
    fut = cli.call_async(req)
    assert spin_until(ex, fut.done, 30.0)
    return fut.result()


@pytest.fixture
def client():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    node = rclpy.create_node('param_client', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_recorder_describes_every_parameter_and_keeps_its_clock(tmp_path, client):
    node, ex = client
    rec = start(tmp_path, 'recorder', [f'bag_path:={tmp_path / "bag"}', 'use_sim_time:=true'])
    try:
        describe = node.create_client(DescribeParameters, '/recorder/describe_parameters')
        got = {d.name: d for d in call(ex, describe, DescribeParameters.Request(
            names=[p.name for p in RECORDER])).descriptors}
        assert set(got) == {p.name for p in RECORDER}, rec.log()[-2000:]
        for p in RECORDER:
            assert (got[p.name].type, got[p.name].read_only) == (TYPES[p.type_name], True), p.name
        assert got['depth'].integer_range[0].from_value == 1
        setp = node.create_client(SetParameters, '/recorder/set_parameters')
        off = ParameterMsg(name='use_sim_time', value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                                      bool_value=False))
        r = call(ex, setp, SetParameters.Request(parameters=[off])).results[0]
        assert not r.successful and 'read-only' in r.reason
        assert rec.alive()
    finally:
        rc = rec.stop()
    assert rc == 0, rec.log()[-2000:]
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file()


@pytest.mark.parametrize('executable, param, message', [
    ('recorder', 'depth:=0', 'recorder config depth'),
    ('recorder', 'flush_interval_s:=1', 'recorder config flush_interval_s'),
    ('speed_profile', 'period_s:=0.0', 'speed_profile config period_s'),
    ('speed_profile', 'control_rate_hz:=-5.0', 'speed_profile config control_rate_hz'),
])
def test_a_bad_value_exits_2_with_one_line(tmp_path, executable, param, message):
    proc = start(tmp_path, executable, [param, f'bag_path:={tmp_path / "bag"}'] if executable == 'recorder'
                 else [param])
    deadline = time.monotonic() + TIMEOUT
    while proc.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    rc = proc.stop()
    log = proc.log()
    assert rc == 2, log[-2000:]
    errors = [ln for ln in log.splitlines() if 'configuration error' in ln]
    assert len(errors) == 1 and message in errors[0], log[-2000:]
    assert 'Traceback' not in log
