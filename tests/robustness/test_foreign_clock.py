"""Issue 12 item 17: one foreign /clock message at t = 1e6 s does not end the speed profile.

The test is the sim: it publishes /clock in 1 ms steps from t = 5 s, and one
message at t = 1e6 s in the middle of the 0.1 s profile.  The player must warn,
ignore it and end only after 0.1 s of the real simulated time.
"""
from __future__ import annotations

from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock

from ctamd_testing.process import NodeProcess, node_command, ros_env

TIMEOUT = 60.0


def stamp(t_ns: int) -> Clock:
    return Clock(clock=Time(sec=t_ns // 10 ** 9, nanosec=t_ns % 10 ** 9))


def test_a_foreign_clock_jump_is_refused(tmp_path, ros, ros_domain):
    from ctamd_interfaces.msg import EngineCommand
    got = ros.collect(EngineCommand, 'engine/command', 1000)
    cmd = node_command('ctamd_bringup', 'speed_profile', 'ctamd_bringup.profile_node')
    with NodeProcess(cmd, ros_env(ros_domain), tmp_path / 'speed_profile.log',
                     ['-p', 'use_sim_time:=true', '-p', 'profile:=3000:0.1']) as node:
        clock = ros.publisher(Clock, '/clock', 10)
        assert ros.spin_until(lambda: clock.get_subscription_count() > 0, TIMEOUT, alive=[node])
        t_ns, ms = 5 * 10 ** 9, 10 ** 6
        while not got:                                      # until the player runs
            clock.publish(stamp(t_ns))
            assert ros.spin_until(lambda: False, 0.01, alive=[node]) is False
            t_ns += ms
        t_start = t_ns
        for _ in range(20):
            clock.publish(stamp(t_ns))
            ros.spin_until(lambda: False, 0.01, alive=[node])
            t_ns += ms
        clock.publish(stamp(10 ** 15))                      # the foreign message: t = 1e6 s
        ros.spin_until(lambda: False, 0.5, alive=[node])
        assert node.alive(), f'the profile ended on the foreign clock\n{node.log()}'
        assert 'jumped' in node.log(), node.log()
        while node.alive() and t_ns < t_start + 2000 * ms:
            clock.publish(stamp(t_ns))
            ros.spin_until(lambda: False, 0.01)
            t_ns += ms
        assert node.wait(TIMEOUT) == 0, node.log()
        assert 0.07 <= (t_ns - t_start) * 1e-9 < 0.5, f'ended after {(t_ns - t_start) * 1e-9} s simulated'
