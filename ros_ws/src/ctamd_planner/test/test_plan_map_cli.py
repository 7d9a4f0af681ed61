"""plan_map's command line: bad arguments are one line and exit 2; a small map is written with its plots."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ctamd_planner.map_file import PlanMap
from ctamd_planner.plan_map import main, parse_speeds

BAD = [
    ([], '--out'),                                                  # required
    (['--rpm', '7000:500:250'], 'START <= STOP'),
    (['--rpm', '500:7000:0'], 'STEP > 0'),
    (['--rpm', '500:7000'], 'three numbers'),
    (['--rpm', 'fast'], 'numbers'),
    (['--rpm', '3000,nan'], 'finite'),
    (['--rpm', '0,3000'], '(0, '),
    (['--bus-voltage', '-5'], '--bus-voltage'),
    (['--bus-voltage', '2000'], '--bus-voltage'),
    (['--gas-force', '-1'], '--gas-force'),
    (['--gas-force', '150', '--kind', 'intake'], 'exhaust opening only'),
    (['--kind', 'diesel'], '--kind'),
    (['--direction', 'sideways'], '--direction'),
    (['--method', 'baseline'], 'invalid choice'),
    (['--method', 'simplex'], 'invalid choice'),
    (['--workers', '0'], '--workers'),
    (['--workers', 'two'], 'invalid int'),
    (['--max-evaluations', '5'], '--max-evaluations'),
    (['--hump-velocity', '0.5'], '--hump-velocity'),
    (['--time-margin', '0.3'], '--time-margin'),
    (['--model-file', '/nonexistent/actuator.yaml'], '--model-file'),
    (['--no-such-option'], 'unrecognized'),
]


@pytest.mark.parametrize('argv,words', BAD, ids=[' '.join(a) or 'no-out' for a, _ in BAD])
def test_bad_arguments_are_one_line_and_exit_2(argv, words, tmp_path, capsys):
    out = [] if argv == [] else ['--out', str(tmp_path / 'm')]
    assert main(argv + out) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('plan_map: error: ') and words in err, err
    assert not (tmp_path / 'm').exists()


def test_speed_ranges_are_inclusive():
    assert parse_speeds('500:7000:250') == [500.0 + 250.0 * i for i in range(27)]
    assert parse_speeds('3000,1000,3000') == [1000.0, 3000.0]


def test_the_module_exits_2_with_one_line():
    r = subprocess.run([sys.executable, '-m', 'ctamd_planner.plan_map', '--out', 'x', '--kind', 'diesel'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count('\n') == 1 and 'Traceback' not in r.stderr, r.stderr


def test_a_small_map_is_written_with_progress_and_plots(tmp_path, capsys):
    out = tmp_path / 'maps' / 'run1'
    rc = main(['--rpm', '3000,3500', '--direction', 'open', '--kind', 'intake,exhaust', '--max-evaluations', '200',
               '--workers', '1', '--out', str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    # exhaust without gas is the intake problem: one chain fills both series, each point counts twice
    points = [ln for ln in err.splitlines() if ln.startswith('plan_map: point ')]
    assert [ln.split()[2] for ln in points] == ['2/4', '4/4'], err
    assert all('elapsed' in ln and 'ETA' in ln and ' mJ ' in ln for ln in points), err
    chains = [ln for ln in err.splitlines() if ln.startswith('plan_map: chain ')]
    assert len(chains) == 1 and 'chain 1/1 intake/open 24 V: 2 ok' in chains[0], err
    pm = PlanMap.load(out)
    assert [(p.kind, p.rpm) for p in pm.points] == [('intake', 3000.0), ('intake', 3500.0),
                                                    ('exhaust', 3000.0), ('exhaust', 3500.0)]
    assert all(p.status == 'ok' and p.loss > 0 and p.evaluations > 0 and p.peak_voltage > 0 for p in pm.points)
    assert all(e is not None and e.current is not None and e.x is not None for e in pm.entries)
    assert pm.meta.max_evaluations == 200 and pm.meta.yardstick == ''
    for name in ('loss_vs_speed.png', 'loss_heatmap.png'):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert not (out / 'gap_vs_speed.png').exists()           # no reference asked for
    assert json.loads((out / 'map.json').read_text())['meta_digest'] == pm.meta.digest()
