"""Issue 12 item 5: the launch file's arguments, bag name and temporary files.

There is no ``ros2 launch`` (and no ``launch`` package) on this machine: the
launch file's logic lives in plain functions (ctamd_bringup.launch_run) that
the launch file's OpaqueFunction calls; they are tested here, and through the
launch file itself with recording stand-ins for launch's types
(test_launch_matches_supervisor._load_launch).

Before: ``record:=maybe`` was silently false, the default bag was
``bags/run_ctamd_launch_<random>``, and every launch left a ``ctamd_launch_*``
folder in the temp directory.
"""
import re
import subprocess
import sys
import tempfile
from datetime import datetime
from pathlib import Path

import pytest

from ctamd_bringup.launch_run import LaunchArgumentError, launch_run, parse_bool

from test_launch_matches_supervisor import BASE, LAUNCH, _load_launch


@pytest.mark.parametrize('text, value', [('true', True), ('True', True), ('1', True), ('yes', True),
                                         ('false', False), ('FALSE', False), ('0', False), ('no', False)])
def test_record_takes_the_usual_booleans(text, value):
    assert parse_bool('record', text) is value


@pytest.mark.parametrize('text', ['maybe', '', 'tru', '2', ' '])
def test_record_maybe_is_an_error(text):
    with pytest.raises(LaunchArgumentError, match=r"record:=.* must be true or false"):
        parse_bool('record', text)


def test_record_maybe_through_the_launch_file_is_an_error(monkeypatch):
    with pytest.raises(LaunchArgumentError, match='record'):
        _load_launch(monkeypatch, {'params': str(BASE), 'record': 'maybe'})


def test_the_default_bag_is_bags_run_date_time(monkeypatch):
    before = datetime.now().replace(microsecond=0)
    nodes = _load_launch(monkeypatch, {'params': str(BASE), 'record': 'true'})
    rec = [n for n in nodes if n.kwargs['name'] == 'recorder'][0]
    bag = rec.kwargs['parameters'][1]['bag_path']
    assert re.fullmatch(r'bags/run_\d{8}_\d{6}', bag), bag
    assert datetime.strptime(bag[len('bags/run_'):], '%Y%m%d_%H%M%S') >= before


def test_a_given_bag_name_is_kept(tmp_path):
    run = launch_run({'params': str(BASE), 'profile': '', 'method': '', 'topology': '', 'record': 'yes',
                      'bag': str(tmp_path / 'b')})
    assert [s.parameters['bag_path'] for s in run.nodes if s.name == 'recorder'] == [str(tmp_path / 'b')]


CHILD = f"""
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
import pytest
from test_launch_matches_supervisor import BASE, _load_launch
mp = pytest.MonkeyPatch()
nodes = _load_launch(mp, {{'params': str(BASE), 'profile': '6000:0.1', 'record': 'true', 'bag': 'x'}})
files = {{n.kwargs['parameters'][0] for n in nodes}}
assert len(files) == 1
import os
f = files.pop()
assert os.path.exists(f)
print(f)
"""


def test_a_launch_leaves_no_folder_in_the_temp_directory(tmp_path):
    # the launch process (here a child python) writes the run's YAML at start and removes it at exit
    env_tmp = tmp_path / 'tmp'
    env_tmp.mkdir()
    import os
    env = {**os.environ, 'TMPDIR': str(env_tmp)}
    out = subprocess.run([sys.executable, '-c', CHILD], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    used = Path(out.stdout.strip().splitlines()[-1])
    assert str(used).startswith(str(env_tmp)), used          # it was in the temp directory ...
    assert not used.exists()                                  # ... and is gone
    assert list(env_tmp.iterdir()) == []
    assert tempfile.gettempdir() != str(env_tmp)
