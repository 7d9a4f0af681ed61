import pytest

from ctamd_bringup.profile import Playback, ProfileError, SpeedTrace, load_speed


def _write(tmp_path, text):
    f = tmp_path / 'trace.csv'
    f.write_text(text)
    return f


def test_trace_interpolates_between_rows_and_holds_the_last(tmp_path):
    f = _write(tmp_path, '# a comment\ntime_s,speed_rpm\n0,800\n1.0,800\n\n2.0,3000\n2.5,1000\n')
    tr = SpeedTrace.from_csv(f)
    assert tr.duration == 2.5
    assert tr.speed(0.5) == 800
    assert tr.speed(1.5) == pytest.approx(1900)      # half-way up the ramp
    assert tr.speed(2.25) == pytest.approx(2000)
    assert tr.speed(10.0) == 1000
    assert load_speed('3000:0.1', str(f)).duration == 2.5      # the trace wins over the profile
    assert load_speed('3000:0.1', '').duration == pytest.approx(0.1)
    play = Playback(tr, hold_after_s=0.0, period_s=0.001)
    play.advance(5.0)
    play.advance(5.05)
    assert not play.finished


@pytest.mark.parametrize('body, line, words', [
    ('0,800\n1,900\n', 1, 'header'),
    ('time_s,speed_rpm\n0,800\n1,900,3\n', 3, '2 columns'),
    ('time_s,speed_rpm\n0,800\n1,abc\n', 3, 'numbers expected'),
    ('time_s,speed_rpm\n0,800\n1,nan\n', 3, 'must be in (0, 20000] rpm'),
    ('time_s,speed_rpm\n0,800\nnan,900\n', 3, 'not a finite number'),
    ('time_s,speed_rpm\n0,800\n1,25000\n', 3, 'must be in (0, 20000] rpm'),
    ('time_s,speed_rpm\n0,800\n1,0\n', 3, 'must be in (0, 20000] rpm'),
    ('time_s,speed_rpm\n0,800\n2,900\n1.5,900\n', 4, 'not after the previous'),
    ('time_s,speed_rpm\n0,800\n1,900\n1,950\n', 4, 'not after the previous'),
    ('time_s,speed_rpm\n0.5,800\n1,900\n', 2, 'start at time 0'),
])
def test_bad_traces_name_their_line(tmp_path, body, line, words):
    f = _write(tmp_path, body)
    with pytest.raises(ProfileError) as e:
        SpeedTrace.from_csv(f)
    assert f'line {line}:' in str(e.value) and words in str(e.value)


def test_short_empty_and_missing_traces(tmp_path):
    with pytest.raises(ProfileError, match='at least two rows'):
        SpeedTrace.from_csv(_write(tmp_path, 'time_s,speed_rpm\n0,800\n'))
    with pytest.raises(ProfileError, match='empty trace'):
        SpeedTrace.from_csv(_write(tmp_path, '\n# nothing\n'))
    with pytest.raises(ProfileError, match='cannot read'):
        SpeedTrace.from_csv(tmp_path / 'missing.csv')


def test_the_shipped_600_s_trace_is_the_generator_s_and_covers_every_band(tmp_path):
    import runpy
    from pathlib import Path

    import numpy as np

    from ctamd_bringup.analysis import BAND_EDGES, time_in_bands
    root = Path(__file__).resolve().parents[1]
    shipped = root / 'config' / 'traces' / 'drive_cycle_600s.csv'
    tr = SpeedTrace.from_csv(shipped)
    assert tr.duration == 600.0 and 700.0 <= tr.rpm.min() and tr.rpm.max() <= 6000.0   # inside the planner's map
    share = time_in_bands(tr.times, tr.rpm, BAND_EDGES) / tr.duration
    assert np.all(share > 0.1), share
    script = root.parents[2] / 'scripts' / 'make_trace.py'
    if not script.exists():
        pytest.skip('scripts/make_trace.py is not beside this package (installed elsewhere)')
    runpy.run_path(str(script), run_name='make_trace')['main'](['--seed', '11', '--out', str(tmp_path / 'again.csv')])
    assert (tmp_path / 'again.csv').read_bytes() == shipped.read_bytes()      # seeded: the same file
