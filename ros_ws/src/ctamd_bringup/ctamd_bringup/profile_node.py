"""``ros2 run ctamd_bringup speed_profile``: play an engine-speed profile.

Publishes ctamd_interfaces/EngineCommand on ``engine/command`` every
``period_s`` of simulated time, following the profile, or the
``trace_file`` CSV when one is given (see :mod:`ctamd_bringup.profile`); time starts at the first /clock tick.  When
the profile ends (plus ``hold_after_s``) the node exits with code 0, which
is how the supervisor knows a run is complete.  About once a second of wall
time it logs ``progress t=… s`` (the main job's progress bar follows it).  It runs on simulated time by
default and plays nothing before /clock arrives; a /clock jump (a foreign
publisher) is ignored with a warning (:class:`ctamd_bringup.profile.Playback`).

Parameters: :data:`ctamd_bringup.parameters.SPEED_PROFILE` (all read-only; the
README's table and config/speed_profile.yaml are generated from it).
"""
from __future__ import annotations

import sys
import time

from ctamd_interfaces.msg import EngineCommand
from rclpy.node import Node
from ctamd_runtime.run import ENGINE_COMMAND_QOS, declare_schema, run_node

from .parameters import SPEED_PROFILE
from .profile import Playback, ProfileError, TimeJump, load_speed


PROGRESS_EVERY_S = 1.0      # wall time between two "progress t=" lines


class ProfilePlayer(Node):
    def __init__(self):
        super().__init__('speed_profile')
        cfg = declare_schema(self, SPEED_PROFILE)
        self.profile = load_speed(cfg['profile'], cfg['trace_file'])
        self.playback = Playback(self.profile, cfg['hold_after_s'], cfg['period_s'])
        # reliable and latched: a driver or sim that starts late still gets the speed
        self.pub = self.create_publisher(EngineCommand, 'engine/command', ENGINE_COMMAND_QOS)
        self.finished = False
        self.last_logged = None
        self.last_progress = 0.0      # wall time of the last progress line (the main job's progress bar)
        self.create_timer(cfg['period_s'], self._tick)
        self.get_logger().info(f'playing {self.profile} ({self.profile.duration:g} s simulated)')

    def _tick(self):
        now = self.get_clock().now()
        if now.nanoseconds == 0:
            return  # no /clock yet
        try:
            t = self.playback.advance(now.nanoseconds * 1e-9)
        except TimeJump as e:
            self.get_logger().warning(str(e), throttle_duration_sec=5.0)
            return
        msg = EngineCommand()
        msg.header.stamp = now.to_msg()
        msg.speed_rpm = float(self.profile.speed(t))
        self.pub.publish(msg)
        if self.last_logged is None or abs(msg.speed_rpm - self.last_logged) >= 500:
            self.last_logged = msg.speed_rpm
            self.get_logger().info(f't={t:.3f} s: {msg.speed_rpm:.0f} rpm')
        if time.monotonic() - self.last_progress >= PROGRESS_EVERY_S:
            self.last_progress = time.monotonic()
            self.get_logger().info(f'progress t={t:.3f} s of {self.playback.end:.3f} s')
        if self.playback.finished:
            self.get_logger().info(f'profile finished at t={t:.3f} s')
            self.finished = True


def main(args=None):
    return run_node(ProfilePlayer, name='speed_profile', args=args, config_errors=(ProfileError,),
                    finished=lambda node: node.finished)

if __name__ == '__main__':
    sys.exit(main())
