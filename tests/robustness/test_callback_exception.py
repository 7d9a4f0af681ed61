"""Issue 12 item 11: a callback's exception never ends a node.

A ``set_parameters`` request carrying ParameterValue type 255 makes rclpy's
parameter service raise ValueError inside the executor.  The node must log
it, count it and go on serving: a later request is answered.
"""
from __future__ import annotations

from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters

from ctamd_testing.process import NodeProcess, node_command, ros_env

TIMEOUT = 60.0


def test_a_type_255_parameter_request_is_logged_counted_and_survived(tmp_path, ros, ros_domain):
    cmd = node_command('ctamd_bringup', 'speed_profile', 'ctamd_bringup.profile_node')
    # sim time and no /clock: the player waits for ever, so only the request can end it
    with NodeProcess(cmd, ros_env(ros_domain), tmp_path / 'speed_profile.log',
                     ['-p', 'use_sim_time:=true']) as node:
        set_cli = ros.client(SetParameters, '/speed_profile/set_parameters')
        assert ros.wait_for_service(set_cli, TIMEOUT), node.log()
        bad = SetParameters.Request(parameters=[ParameterMsg(name='hold_after_s', value=ParameterValue(type=255))])
        ros.send(set_cli, bad)            # rclpy never answers it: its service raised
        assert ros.spin_until(lambda: 'callback errors: 1' in node.log(), TIMEOUT, alive=[node]), node.log()
        assert 'ValueError' in node.log()

        get_cli = ros.client(GetParameters, '/speed_profile/get_parameters')
        resp = ros.call(get_cli, GetParameters.Request(names=['period_s']), TIMEOUT)
        assert [v.double_value for v in resp.values] == [0.001]     # still serving
        assert node.alive(), node.log()
        assert node.stop() == 0, node.log()
