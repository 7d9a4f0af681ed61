"""Issue 12 item 2: speed_profile and recorder run on simulated time without the engine YAML.

Started with no parameters at all, speed_profile must wait for /clock (not
play its profile on wall time and exit), then play it in simulated time; the
recorder must follow /clock too.
"""
from __future__ import annotations

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rosgraph_msgs.msg import Clock

from ctamd_testing.process import NodeProcess, node_command, ros_env

TIMEOUT = 60.0


def start(tmp_path, domain, exe, module, *params):
    cmd = node_command('ctamd_bringup', exe, module)
    args = [a for kv in params for a in ('-p', kv)]
    return NodeProcess(cmd, ros_env(domain), tmp_path / f'{exe}.log', args)


def test_speed_profile_waits_for_clock_then_plays_in_simulated_time(tmp_path, ros, ros_domain):
    from ctamd_interfaces.msg import EngineCommand
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = ros.collect(EngineCommand, 'engine/command', qos)
    with start(tmp_path, ros_domain, 'speed_profile', 'ctamd_bringup.profile_node') as node:
        cli = ros.client(GetParameters, '/speed_profile/get_parameters')
        resp = ros.call(cli, GetParameters.Request(names=['use_sim_time']), TIMEOUT)
        assert resp.values[0].bool_value is True, node.log()
        ros.spin(3.0)                                        # 30 profiles' worth of wall time
        assert node.alive() and not got, f'played without /clock: {len(got)} commands\n{node.log()}'

        clock = ros.publisher(Clock, '/clock', 10)
        t_ns = 5 * 10 ** 9
        while node.alive() and t_ns < 7 * 10 ** 9:          # 1 ms steps from t = 5 s
            clock.publish(Clock(clock=Time(sec=t_ns // 10 ** 9, nanosec=t_ns % 10 ** 9)))
            ros.spin(0.01)
            t_ns += 10 ** 6
        assert node.wait(TIMEOUT) == 0, node.log()
        assert t_ns < 6 * 10 ** 9, 'the 0.1 s profile took more than 1 s of simulated time'
        ros.spin(0.5)
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got]
        assert stamps and 5.0 <= min(stamps) and max(stamps) < 5.2, stamps[:3] + stamps[-3:]


def test_the_recorder_follows_clock_by_default_and_keeps_it(tmp_path, ros, ros_domain):
    """... and (item 20) the default, set at start-up, is read-only like a given value."""
    with start(tmp_path, ros_domain, 'recorder', 'ctamd_bringup.recorder_node', f'bag_path:={tmp_path / "bag"}') as rec:
        cli = ros.client(GetParameters, '/recorder/get_parameters')
        resp = ros.call(cli, GetParameters.Request(names=['use_sim_time']), TIMEOUT)
        assert resp.values[0].bool_value is True, rec.log()
        off = ParameterMsg(name='use_sim_time', value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                                      bool_value=False))
        setp = ros.client(SetParameters, '/recorder/set_parameters')
        r = ros.call(setp, SetParameters.Request(parameters=[off]), TIMEOUT).results[0]
        assert not r.successful and 'read-only' in r.reason, r
        resp = ros.call(cli, GetParameters.Request(names=['use_sim_time']), TIMEOUT)
        assert resp.values[0].bool_value is True
