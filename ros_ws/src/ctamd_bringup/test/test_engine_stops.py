"""Issue 12 item 19, the main job's side in-process: a Ctrl-C during the analysis ends in a clear
message and exit code 130, not a traceback.  (tests/robustness/test_main_job_stops.py sends the
real signals to the real main job.)"""
from pathlib import Path

import pytest

from ctamd_bringup import analyze, engine


def test_ctrl_c_during_the_analysis_is_a_clear_message(tmp_path, monkeypatch, capsys):
    bag = tmp_path / 'run' / 'nelder_mead' / 'bag'
    monkeypatch.setattr(engine, 'run_once', lambda run_dir, **kw: ('done', bag))

    def analyse(bag, out, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(analyze, 'analyse', analyse)
    rc = engine.main(['--profile', '6000:0.1', '--out', str(tmp_path / 'run'),
                      '--params', str(Path(engine.__file__).resolve().parents[1] / 'config' / 'engine.yaml')])
    out = capsys.readouterr().out
    assert rc == 130
    assert 'Ctrl-C during the analysis: analysis stopped' in out and str(bag) in out


def test_stop_signals_raise_once_and_never_inside_the_stop():
    import os
    import signal
    from ctamd_bringup.supervisor import Interrupted, StopSignals
    with StopSignals() as sig:
        with pytest.raises(Interrupted) as e:
            os.kill(os.getpid(), signal.SIGTERM)
        assert e.value.signum == signal.SIGTERM and sig.exit_code == 143
        with sig.shielded():
            os.kill(os.getpid(), signal.SIGINT)  # later signals: noted, never raised
            os.kill(os.getpid(), signal.SIGHUP)
        os.kill(os.getpid(), signal.SIGINT)
    assert sig.exit_code == 143
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    with StopSignals() as sig:                   # a first signal inside the stop: recorded, not raised
        with sig.shielded():
            os.kill(os.getpid(), signal.SIGHUP)
        assert sig.exit_code == 129
