"""The main job's --trace options, in-process (the run itself is faked; tests/integration/test_trace_run.py
runs the real one)."""
from pathlib import Path

import pytest
import yaml

from ctamd_bringup import analyze, engine

PARAMS = str(Path(engine.__file__).resolve().parents[1] / 'config' / 'engine.yaml')


def _main(tmp_path, monkeypatch, *args):
    seen = []

    def run_once(run_dir, **kw):
        seen.append(kw)
        return 'done', run_dir / 'bag'

    monkeypatch.setattr(engine, 'run_once', run_once)
    monkeypatch.setattr(analyze, 'analyse', lambda bag, out, **kw: seen.append(kw) or {})
    monkeypatch.setattr(analyze, 'compare', lambda *a, **kw: None)
    rc = engine.main([*args, '--out', str(tmp_path / 'run'), '--params', PARAMS])
    return rc, seen


def test_a_trace_run_is_windowed_and_analysed_up_to_the_trace_end(tmp_path, monkeypatch):
    trace = tmp_path / 't.csv'
    trace.write_text('time_s,speed_rpm\n0,800\n2.5,3000\n')
    rc, seen = _main(tmp_path, monkeypatch, '--trace', str(trace), '--compare')
    assert rc == 0
    runs, analyses = seen[:2], seen[2:]
    assert [r['method'] for r in runs] == ['nelder_mead', 'baseline']
    assert runs[0]['trace'] == trace and runs[0]['recorder'] == {
        'windowed': True, 'window_every_n_events': engine.TRACE_WINDOWS_EVERY, 'window_times': ''}
    assert runs[0]['timeout'] == pytest.approx(1200 + 50 * 2.5)
    assert analyses == [{'until': 2.5}, {'until': 2.5}]
    rc, seen = _main(tmp_path, monkeypatch, '--profile', '3000:0.1', '--window-times', '0.01-0.02')
    assert seen[0]['recorder'] == {'windowed': True, 'window_every_n_events': 0, 'window_times': '0.01-0.02'}
    rc, seen = _main(tmp_path, monkeypatch, '--profile', '3000:0.1')
    assert seen[0]['recorder'] == {} and seen[0]['trace'] is None and seen[1] == {'until': None}


@pytest.mark.parametrize('args, words', [
    (['--trace', 'MISSING.csv'], 'cannot read speed trace'),
    (['--trace', 'BAD.csv'], 'line 3: speed_rpm=nan'),
    (['--trace', 'BAD.csv', '--profile', '3000:0.1'], 'not both'),
    (['--window-times', '5-1'], 'START < END'),
    (['--windows', '-1'], '>= 0'),
])
def test_bad_trace_options_are_usage_errors(tmp_path, monkeypatch, capsys, args, words):
    (tmp_path / 'BAD.csv').write_text('time_s,speed_rpm\n0,800\n1,nan\n')
    args = [str(tmp_path / a) if a.endswith('.csv') else a for a in args]
    with pytest.raises(SystemExit) as e:
        _main(tmp_path, monkeypatch, *args)
    assert e.value.code == 2 and words in capsys.readouterr().err


def test_node_parameters_are_added_to_the_run_yaml(tmp_path):
    f = tmp_path / 'engine.yaml'
    f.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'use_sim_time': True}},
                                 'recorder': {'ros__parameters': {'depth': 10}}}))
    engine.add_node_params(f, {'recorder': {'windowed': True}, 'speed_profile': {'trace_file': '/x.csv'}, 'sim': {}})
    doc = yaml.safe_load(f.read_text())
    assert doc['recorder']['ros__parameters'] == {'depth': 10, 'windowed': True}
    assert doc['speed_profile']['ros__parameters'] == {'trace_file': '/x.csv'} and 'sim' not in doc
