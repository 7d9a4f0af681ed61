"""The composed node on its own: ``ros2 run ctamd_bringup composed --ros-args --params-file engine.yaml``.

It takes the engine YAML's driver: and sim: sections as the separate nodes do (a composed:
section wins over them), runs its time without waiting on anyone (here no planner: it starts
after ``planner_wait_s``), publishes the separate nodes' topics at their decimations, serves the
driver's and the sim's services under /composed, and stops cleanly on Ctrl-C.
"""
from __future__ import annotations

import os

import yaml
from ctamd_interfaces.msg import ActuatorState, ControllerState, EngineState
from ctamd_interfaces.srv import SetFault
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool

from ctamd_bringup.suite import default_params_file
from ctamd_runtime.run import LOCKSTEP_QOS
from ctamd_testing.process import NodeProcess, final_counters, node_command, ros_env
from ctamd_testing.ros import RosHarness

TIMEOUT = 120.0
VALVES = ['cyl1_intake_a', 'cyl1_exhaust_a']


def test_composed_node_takes_the_engine_yaml_runs_publishes_serves_and_stops(tmp_path):
    doc = yaml.safe_load(default_params_file().read_text())
    doc['driver']['ros__parameters'].update(controller_state_decimation=7, plan_method='reference')
    doc['sim']['ros__parameters'].update(joint_states_every=5, valves={'names': VALVES})
    doc['composed'] = {'ros__parameters': {'planner_wait_s': 0.0, 'driver': {'plan_method': 'baseline'}}}
    params = tmp_path / 'engine.yaml'
    params.write_text(yaml.safe_dump(doc, sort_keys=False))
    domain = int(os.environ['ROS_DOMAIN_ID'])
    ros = RosHarness('composed_test', domain)
    clock = ros.collect(Clock, '/clock', LOCKSTEP_QOS)
    cs = ros.collect(ControllerState, 'controller_state', LOCKSTEP_QOS)
    es = ros.collect(EngineState, 'engine/state', LOCKSTEP_QOS)
    node = NodeProcess(node_command('ctamd_bringup', 'composed'), ros_env(domain), tmp_path / 'composed.log',
                       ['--params-file', str(params)]).start()
    try:
        get = ros.client(GetParameters, '/composed/get_parameters')
        names = ['driver.controller_state_decimation', 'driver.plan_method', 'sim.joint_states_every',
                 'sim.valves.names', 'use_sim_time', 'control_rate_hz']
        resp = ros.call(get, GetParameters.Request(names=names), TIMEOUT, attempts=4)
        got = dict(zip(names, (parameter_value_to_python(v) for v in resp.values)))
        assert got == {'driver.controller_state_decimation': 7, 'driver.plan_method': 'baseline',
                       'sim.joint_states_every': 5, 'sim.valves.names': VALVES, 'use_sim_time': False,
                       'control_rate_hz': 20000.0}
        # time runs: /clock at sim.clock.rate_hz 1 kHz = every 20 steps, controller_state every 7
        assert ros.spin_until(lambda: clock and clock[-1].clock.nanosec >= 50_000_000 and len(cs) >= 10,
                              TIMEOUT, alive=[node]), node.log()[-3000:]
        # (in order; a test client on a loaded machine may miss some of a loop this fast)
        ns = [c.clock.sec * 10 ** 9 + c.clock.nanosec for c in clock]
        assert all(b > a and (b - a) % (20 * 50_000) == 0 for a, b in zip(ns, ns[1:]))
        assert all(m.step % 7 == 0 for m in cs) and list(cs[0].valve_names) == VALVES
        assert es and all(b.step > a.step for a, b in zip(es, es[1:]))
        fault = ros.client(SetFault, '/composed/set_fault')
        ok = ros.call(fault, SetFault.Request(valve_name=VALVES[0], fault=ActuatorState.FAULT_STUCK), TIMEOUT)
        bad = ros.call(fault, SetFault.Request(valve_name='cyl9_intake_z', fault=1), TIMEOUT)
        assert ok.success and 'stuck' in ok.message and not bad.success and 'cyl9_intake_z' in bad.message
        enable = ros.call(ros.client(SetBool, '/composed/enable'), SetBool.Request(data=False), TIMEOUT)
        assert enable.success and 'disabled' in enable.message
    finally:
        ros.close()
        rc = node.stop()
    assert rc == 0, node.log()[-3000:]
    final = final_counters(node.log(), 'composed')
    assert final['steps'] >= 1000 and final['plan_requests'] == 0           # no planner here
