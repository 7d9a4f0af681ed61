"""Issue 12 item 18: a wrong-typed publisher must not replace the real data in the bag.

A ``std_msgs/String`` publisher on /diagnostics exists before the recorder
starts.  Then a real sim (free_run) publishes its DiagnosticArray there.  The
bag must hold /diagnostics as diagnostic_msgs/msg/DiagnosticArray with the sim's
messages in it, and the recorder must warn about the impostor, naming the
topic, its type and its node, and count it in its final report.  Before the
fix the recorder took the first publisher's type (String) and recorded only
what that one sent.
"""
from __future__ import annotations

import re

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import String

from ctamd_bringup.bag_io import open_reader
from ctamd_testing.process import NodeProcess, node_command, ros_env
from ctamd_testing.ros import RosHarness

TIMEOUT = 90.0
DIAG = 'diagnostic_msgs/msg/DiagnosticArray'


def test_a_string_publisher_on_diagnostics_does_not_replace_the_real_diagnostics(tmp_path, ros, ros_domain):
    with RosHarness('impostor', ros_domain) as other:        # its own participant: one type per topic there
        _record_beside(other, tmp_path, ros, ros_domain)


def _record_beside(other, tmp_path, ros, ros_domain):
    impostor = other.publisher(String, '/diagnostics', 10)     # on the graph: what the recorder discovers
    impostor.publish(String(data='not diagnostics'))
    bag = tmp_path / 'bag'
    env = ros_env(ros_domain)
    rec = NodeProcess(node_command('ctamd_bringup', 'recorder'), env, tmp_path / 'recorder.log',
                      ['-p', f'bag_path:={bag}', '-p', 'use_sim_time:=false']).start()
    sim = None
    try:
        rec.wait_for_log(r'recording \d+ topics', TIMEOUT)
        # the recorder has seen the impostor before any real diagnostics exist
        rec.wait_for_log(r'/diagnostics.*std_msgs/msg/String', TIMEOUT)
        sim = NodeProcess(node_command('ctamd_sim', 'sim'), env, tmp_path / 'sim.log',
                          ['-p', 'mode:=free_run', '-p', 'valves.names:=[cyl1_intake_a]',
                           '-p', 'diagnostics_period:=0.2']).start()
        real = ros.collect(DiagnosticArray, '/diagnostics')
        rec.wait_for_log(r'recording /diagnostics \[diagnostic_msgs/msg/DiagnosticArray\]', TIMEOUT)
        n0 = len(real)
        assert ros.spin_until(lambda: len(real) >= n0 + 10, TIMEOUT, alive=[sim, rec]), sim.log()
        assert sim.stop() == 0, sim.log()
        ros.spin(1.0)                                  # the last ones reach the recorder
    finally:
        if sim is not None:
            sim.stop()
        assert rec.stop() == 0, rec.log()
    log = rec.log()
    warning = [ln for ln in log.splitlines() if 'std_msgs/msg/String' in ln and 'WARN' in ln]
    assert warning and '/diagnostics' in warning[0] and 'impostor' in warning[0], log[-3000:]
    assert re.search(r'mismatched publishers: 1\b', log), log[-3000:]

    with open_reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        assert [c.msgtype for c in conns] == [DIAG], [c.msgtype for c in conns]
        names = set()
        for conn, _t, raw in reader.messages(connections=conns):
            names.update(st.name for st in reader.deserialize(raw, conn.msgtype).status)
    assert any('sim' in n for n in names), names
