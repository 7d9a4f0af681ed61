"""A plain Fast DDS participant for test_network_isolation (run inside the test's namespace).

    python netns_probe.py TOPIC_PREFIX CONTROL_TOPIC SECONDS
Default Fast DDS transports (no profile), the domain from ROS_DOMAIN_ID.  Lists the
topics it discovers and subscribes to every discovered one; stops when the control
topic was seen and SECONDS more passed, or after 4*SECONDS; prints one JSON line:
{"topics": [...], "messages": {topic: count}}.
"""
import importlib
import json
import sys
import time

import rclpy
from rclpy.qos import qos_profile_sensor_data


def get_message(type_name):
    pkg, _msg, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


control, wait_s = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node('netns_probe')
counts, subs = {}, {}
t0 = time.monotonic()
seen_control = None
while time.monotonic() - t0 < 4 * wait_s:
    rclpy.spin_once(node, timeout_sec=0.1)
    for name, types in node.get_topic_names_and_types():
        if name not in subs and types and not name.startswith('/rosout') and name != '/parameter_events':
            counts.setdefault(name, 0)
            def count(_m, name=name):
                counts[name] += 1
            try:
                subs[name] = node.create_subscription(get_message(types[0]), name, count, qos_profile_sensor_data)
            except (ValueError, ModuleNotFoundError, AttributeError):
                subs[name] = None
    if control in subs and seen_control is None:
        seen_control = time.monotonic()
    if seen_control is not None and time.monotonic() - seen_control > wait_s:
        break
print(json.dumps({'topics': sorted(subs), 'messages': counts}), flush=True)
node.destroy_node()
rclpy.shutdown()
