"""Bags: custom definitions stored, counts kept, and a torn bag recovered."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip('rosbags')
pytest.importorskip('mcap')

from ctamd_bringup.bag_io import BagWriter, open_reader, reindex, suite_typestore  # noqa: E402

MSG_DIR = Path(__file__).resolve().parents[2] / 'ctamd_interfaces' / 'msg'
ENGINE = 'ctamd_interfaces/msg/EngineState'


def _engine_state(store, step):
    t = store.types
    hdr = t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=step * 50000),
                                   frame_id='')
    return t[ENGINE](header=hdr, step=step, speed_rpm=6000.0, speed_command_rpm=6000.0,
                     crank_angle_deg=step * 1.8 % 720, cycle=0)


def _write(path, n, close=True):
    store = suite_typestore(MSG_DIR)
    w = BagWriter(path, store, flush_interval=0.0)
    w.add_topic('engine/state', ENGINE)
    for k in range(n):
        w.write('engine/state', k * 50000, store.serialize_cdr(_engine_state(store, k), ENGINE))
    if close:
        w.close()
    return w


def _read_in_fresh_process(bag):
    """Decode with nothing but the definitions stored in the bag."""
    code = textwrap.dedent(f'''
        from rosbags.highlevel import AnyReader
        from pathlib import Path
        with AnyReader([Path({str(bag)!r})]) as r:
            steps = [r.deserialize(raw, c.msgtype).step for c, t, raw in r.messages()]
            print(len(steps), steps[-1], r.connections[0].msgtype)
    ''')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True,
                         env={k: v for k, v in os.environ.items() if k != 'AMENT_PREFIX_PATH'})
    return out.stdout.split()


def test_bag_round_trip_in_a_fresh_process(tmp_path):
    bag = tmp_path / 'bag'
    _write(bag, 500)
    assert (bag / 'metadata.yaml').read_text().count('version: 8') == 1
    n, last, msgtype = _read_in_fresh_process(bag)
    assert (int(n), int(last), msgtype) == (500, 499, ENGINE)


def test_a_torn_bag_is_recovered_up_to_the_crash(tmp_path):
    bag = tmp_path / 'bag'
    w = _write(bag, 300, close=False)          # flushed after every message…
    w.writer.storage.bio.flush()
    mcap = next(bag.glob('*.mcap'))
    with open(mcap, 'r+b') as f:               # …then the process "dies" mid-write
        f.truncate(int(mcap.stat().st_size * 0.6) + 3)
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(Exception):
        with open_reader(bag):
            pass
    counts = reindex(bag)
    n = counts['engine/state']
    assert 150 < n < 300                       # everything before the tear
    n_read, last, _ = _read_in_fresh_process(bag)
    assert (int(n_read), int(last)) == (n, n - 1)  # in order, none missing
    assert next(bag.glob('*.mcap.torn'))       # the original is kept
