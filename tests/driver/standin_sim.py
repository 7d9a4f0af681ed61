"""Stand-in lock-step sim process for the driver node tests, used only while
ctamd_sim has no sim_node of its own: ctamd_sim.EngineSim behind the
ActuatorState/ActuatorCommand lock-step (DESIGN §3).

    python standin_sim.py CONFIG.json

Publishes /clock, engine/state and actuator/state of step k, waits for
actuator/command with step = k, integrates to k+1.  State 0 is re-sent every
0.2 s until the first command arrives (discovery).  Counts rejected commands.
"""
import json
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, EngineCommand, EngineState

try:
    from ctamd_sim.engine_sim import EngineSim
except ImportError:   # not installed yet: use the source tree
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'ctamd_sim'))
    from ctamd_sim.engine_sim import EngineSim

QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
                 durability=DurabilityPolicy.VOLATILE)


class StandinSim(Node):
    def __init__(self, cfg):
        super().__init__('sim')
        self.sim = EngineSim(cfg)
        self.names = list(self.sim.valve_names)
        self.pub_clock = self.create_publisher(Clock, '/clock', 10)
        self.pub_state = self.create_publisher(ActuatorState, 'actuator/state', QOS)
        self.pub_engine = self.create_publisher(EngineState, 'engine/state', QOS)
        self.create_subscription(ActuatorCommand, 'actuator/command', self.on_cmd, QOS)
        self.create_subscription(EngineCommand, 'engine/command', self.on_speed, 10)
        self.rejected = 0
        self.started = False
        self.create_timer(0.2, self.kick)
        self.publish()

    def kick(self):
        if not self.started:
            self.publish()

    def on_speed(self, msg):
        try:
            self.sim.set_speed_command(msg.speed_rpm)
        except Exception as e:  # noqa: BLE001
            self.get_logger().warning(f'speed command rejected: {e}')

    def publish(self):
        m = self.sim.measurement
        t = m.time
        sec = int(t)
        stamp = rclpy.time.Time(seconds=sec, nanoseconds=int(round((t - sec) * 1e9))).to_msg()
        self.pub_clock.publish(Clock(clock=stamp))
        e = EngineState()
        e.header.stamp = stamp
        e.step = m.step
        e.speed_rpm, e.speed_command_rpm = float(m.speed_rpm), float(m.speed_command_rpm)
        e.crank_angle_deg, e.cycle = float(m.crank_angle_deg), int(m.cycle)
        self.pub_engine.publish(e)
        s = ActuatorState()
        s.header.stamp = stamp
        s.step = m.step
        s.valve_names = self.names
        s.theta_m, s.omega_m, s.current = m.theta_m.tolist(), m.omega_m.tolist(), m.current.tolist()
        s.lift, s.voltage = m.lift.tolist(), m.voltage.tolist()
        s.seated, s.at_stop = [bool(x) for x in m.seated], [bool(x) for x in m.at_stop]
        s.fault = [int(x) for x in m.fault]
        s.last_impact_velocity = m.last_impact_velocity.tolist()
        s.impact_count = [int(x) for x in m.impact_count]
        self.pub_state.publish(s)

    def on_cmd(self, msg):
        if msg.step != self.sim.step_index or len(msg.voltage) != len(self.names):
            self.rejected += 1
            return
        self.started = True
        self.sim.step(np.asarray(msg.voltage, dtype=float))
        self.publish()


def main():
    cfg = json.loads(open(sys.argv[1]).read()) if len(sys.argv) > 1 else {}
    rclpy.init()
    node = None
    try:
        node = StandinSim(cfg)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            print(json.dumps({'steps': node.sim.step_index, 'rejected': node.rejected}), flush=True)
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
