"""Issue 12 item 10: scripts/bench_driver.py's node benchmark runs to its numbers.

It crashed with IndexError at ``sent[-1]``: the driver waited for an
actuator/command subscriber before its first answer, and the bench has none.
A short run (``--part node --steps 300``) must exit 0 and print its line.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from ctamd_testing.process import ros_env

BENCH = Path(__file__).resolve().parents[2] / 'scripts' / 'bench_driver.py'


def test_the_node_benchmark_completes_and_prints_its_numbers(ros_domain):
    r = subprocess.run([sys.executable, str(BENCH), '--part', 'node', '--steps', '300', '--valves', '4'],
                       env=ros_env(ros_domain), capture_output=True, text=True, timeout=900)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    m = re.search(r'DriverNode state callback, 4 valves: mean (\d+) µs, median (\d+) µs, p99 (\d+) µs, max (\d+) µs', out)
    assert m, out[-3000:]
    assert 0 < int(m[2]) <= int(m[4]), m[0]
