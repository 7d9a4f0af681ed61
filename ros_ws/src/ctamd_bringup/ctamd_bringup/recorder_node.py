"""``ros2 run ctamd_bringup recorder``: record topics to a rosbag2 MCAP bag.

Like ``ros2 bag record`` (which PyPI does not ship): each topic is subscribed
as soon as a publisher appears, with QoS adapted to what the publishers offer
(reliable if they all are, transient-local if they all are, so latched plans
arrive), as raw CDR bytes written straight to the bag — no decode, no copy.
The suite's topics are recorded with the suite's types (:mod:`ctamd_bringup.recording`),
whatever else publishes there; a publisher of another type is warned about
(topic, type, node) and counted in the final report.
With ``windowed`` on, the full-rate topics (``window_topics``) are kept only in
windows around every Nth valve event and the user's ``window_times``, and
decimated elsewhere (:class:`ctamd_bringup.recording.WindowedTopics`): a 600 s
drive cycle stays well under 1 GB.
Timestamps are the node clock (simulated time under use_sim_time), so a rerun
gives the same bag; under use_sim_time the step-rate messages carry their own
stamp (:mod:`ctamd_bringup.stamps`: /clock ticks at 1 kHz, they come at 20 kHz).  Ctrl-C/SIGTERM close the bag; a crash leaves a bag that
``ros2 run ctamd_bringup bag_reindex BAG`` recovers.

Parameters: :data:`ctamd_bringup.parameters.RECORDER` (all read-only; the
README's table and config/recorder.yaml are generated from it).
"""
from __future__ import annotations

import importlib
from datetime import datetime
from pathlib import Path

import sys

import rclpy
from ctamd_interfaces.msg import ValveEvent
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

import yaml
from ctamd_model import ParameterError, load_suite
from ctamd_runtime.run import critical, declare_schema, run_node
from ctamd_runtime.schema import model_overrides

from .bag_io import MODEL_KEY, BagWriter, suite_typestore
from .parameters import RECORDER
from .recording import (SUBSCRIBED_AT_START, TypeGuard, WindowConfig, WindowedTopics,
                        parse_window_topics, parse_windows, suite_type)
from .stamps import STEP_STAMPED_TYPES, first_stamp_ns


UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'     # rmw's name for an endpoint whose node info has not arrived


def message_class(type_name: str):
    """'pkg/msg/Name' → the Python message class."""
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def subscription_qos(offered, depth: int) -> QoSProfile:
    """The QoS that matches every offered profile and loses nothing it can keep."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def bag_qos(q) -> Qos:
    """rclpy QoS → the rosbags record stored as offered_qos_profiles."""
    zero = QosTime(0, 0)
    return Qos(
        history=QosHistory(int(q.history)), depth=int(q.depth),
        reliability=QosReliability(int(q.reliability)), durability=QosDurability(int(q.durability)),
        deadline=zero, lifespan=zero, liveliness=QosLiveliness(int(q.liveliness)),
        liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)


TYPE_CHECK_EVERY = 20    # discovery ticks between two type checks of every topic (1 s at 0.05 s)


class Recorder(Node):
    def __init__(self):
        super().__init__('recorder')
        cfg = declare_schema(self, RECORDER)
        self.sim_time = bool(cfg['use_sim_time'])
        self.bag_path = Path(cfg['bag_path'] or f'bags/run_{datetime.now():%Y%m%d_%H%M%S}')
        self.depth = cfg['depth']
        self.pending = {self.resolve_topic_name(t): t for t in cfg['topics']}
        self.watched = dict(self.pending)     # every recorded topic, for the type check
        n_topics = len(self.pending)
        self.bag = BagWriter(self.bag_path, suite_typestore(), flush_interval=cfg['flush_interval_s'])
        self._store_model(cfg['model_file'], model_overrides(cfg))
        self.windows = self._windows(cfg)
        self.events_topic = self.resolve_topic_name('valve_events')
        self.subs = []
        self.types: dict[str, str] = {}       # topic -> the type it is recorded as
        self.guard = TypeGuard()
        self.ticks = 0
        for topic, name in list(self.pending.items()):
            if name.lstrip('/') in SUBSCRIBED_AT_START:
                self._subscribe(topic, suite_type(name), [], reliable=True)
        # A wall-clock timer: discovery must go on even before /clock ticks.
        self.create_timer(cfg['discovery_period_s'], self._discover,
                          clock=rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME))
        self.get_logger().info(f'recording {n_topics} topics to {self.bag_path} '
                               f'({n_topics - len(self.pending)} subscribed, the rest on discovery)')

    def _windows(self, cfg) -> WindowedTopics | None:
        if not cfg['windowed']:
            return None
        names, periods = parse_window_topics(cfg['window_topics'])
        return WindowedTopics(WindowConfig(
            frozenset(self.resolve_topic_name(t) for t in names), cfg['window_every_n_events'],
            cfg['window_pre_s'], cfg['window_post_s'], tuple(parse_windows(cfg['window_times'])),
            cfg['decimate_period_s'], cfg['window_delay_s'],
            tuple((self.resolve_topic_name(t), s) for t, s in periods.items())))

    def _store_model(self, model_file: str, overrides: dict):
        try:
            params = load_suite(model_file, overrides)
        except ParameterError as e:
            self.get_logger().error(f'model not stored in the bag: {e}')
            return
        self.bag.writer.set_custom_data(MODEL_KEY, yaml.safe_dump(params.to_dict()))

    def _discover(self):
        """Subscribe pending topics as their publishers appear (every tick) and check every topic's
        publishers' types (every TYPE_CHECK_EVERY ticks): one graph query per topic visited."""
        self.ticks += 1
        check_all = self.ticks % TYPE_CHECK_EVERY == 1
        for topic, name in self.watched.items():
            if topic not in self.pending and not check_all:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if topic in self.pending and infos:
                self._adopt(topic, name, infos)
            self._check_types(topic, name, infos)

    def _adopt(self, topic, name, infos):
        type_name = suite_type(name) or infos[0].topic_type     # outside the suite: the first one's
        mine = [i for i in infos if i.topic_type == type_name]
        if not mine:
            return                       # only wrong-typed publishers so far (reported by the check)
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError, ValueError) as e:
            self.get_logger().error(f'cannot record {topic}: type {type_name} unknown ({e})')
            del self.pending[topic]
            return
        self._subscribe(topic, type_name, [i.qos_profile for i in mine], cls=cls)

    def _check_types(self, topic, name, infos):
        """Warn once about each publisher whose type is not the one its topic is recorded as."""
        recorded = self.types.get(topic) or suite_type(name)
        if recorded is None:
            return
        pubs = [(f'{i.node_namespace.rstrip("/")}/{i.node_name}', i.topic_type)
                for i in infos if i.node_name != UNKNOWN_NODE]       # its node is not discovered yet: next time
        for line in self.guard.check(topic, recorded, pubs):
            self.get_logger().warning(line)

    def _subscribe(self, topic, type_name, offered, reliable=False, cls=None):
        cls = cls or message_class(type_name)
        qos = subscription_qos(offered, self.depth)
        if reliable:  # known reliable publishers, subscribed before they exist
            qos.reliability = ReliabilityPolicy.RELIABLE
            qos.durability = DurabilityPolicy.VOLATILE
        self.types[topic] = type_name
        self.bag.add_topic(topic, type_name, [bag_qos(q) for q in offered] or [bag_qos(qos)])
        stamped = self.sim_time and type_name in STEP_STAMPED_TYPES
        self.subs.append(self.create_subscription(cls, topic, lambda data, t=topic: self._write(t, data, stamped),
                                                  qos, raw=True))
        del self.pending[topic]
        self.get_logger().info(f'recording {topic} [{type_name}]')

    def _write(self, topic: str, data: bytes, stamped: bool = False):
        """``stamped``: a step-rate message under use_sim_time, written at its own stamp (:mod:`.stamps`)."""
        now = self.get_clock().now().nanoseconds
        own = first_stamp_ns(data) if stamped else None
        at = now if own is None else own
        win = self.windows
        if win is None:
            self.bag.write(topic, at, data)
            return
        if topic == self.events_topic:
            e = deserialize_message(data, ValveEvent)
            win.event(e.start.sec + e.start.nanosec * 1e-9, e.header.stamp.sec + e.header.stamp.nanosec * 1e-9)
        if win.windowed(topic):
            # Windows are decided on the message's own stamp: the node clock (/clock, decimated)
            # lags the engine's steps.
            stamp = own if stamped else first_stamp_ns(data)
            for t, stamp, raw in win.offer(topic, at if stamp is None else stamp, data, bag_ns=at):
                self.bag.write(t, stamp, raw)
        else:
            self.bag.write(topic, at, data)

    def close(self):
        with critical('closing the bag'):     # launch's follow-up signals wait for metadata.yaml
            if self.windows is not None:
                for t, stamp, raw in self.windows.flush():
                    self.bag.write(t, stamp, raw)
            self.bag.close()
        total = sum(self.bag.counts.values())
        lines = '\n'.join(f'  {n:9d}  {t}' for t, n in sorted(self.bag.counts.items()))
        print(f'[recorder] closed {self.bag_path}: {total} messages\n{lines}\n'
              f'[recorder] {self.guard.report()}', flush=True)
        if self.windows is not None:
            print(f'[recorder] {self.windows.stats.report(self.windows.windows)}', flush=True)


def main(args=None):
    return run_node(Recorder, name='recorder', args=args, config_errors=(ValueError,), on_exit=Recorder.close)

if __name__ == '__main__':
    sys.exit(main())
