import io

from ctamd_bringup.progress import LogFollower, ProgressBar, progress_time


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_bar_shows_engine_time_and_the_real_time_factor_in_place_on_a_terminal():
    out, clock = io.StringIO(), Clock()
    bar = ProgressBar(10.0, stream=out, tty=True, clock=clock)
    bar.update(0.5)                  # the first engine time: start-up is not counted
    clock.t += 10.0
    bar.update(2.5)                  # 2 s of engine time in 10 s of wall
    assert bar.rate == 0.2 and bar.rate_now == 0.2
    text = bar.text()
    assert '2.50/10.00 s engine' in text and 'real-time factor 0.2' in text and 'ETA 38 s' in text
    bar.echo('[engine] a line')
    bar.close()
    screen = out.getvalue()
    assert '\n' not in screen.split('[engine] a line')[0]          # the bar was redrawn in place
    assert screen.split('[engine] a line\n')[1].startswith('\r\033[K[engine] |')   # ... and again under the line
    assert screen.endswith('\n')


def test_bar_prints_periodic_lines_when_not_a_terminal():
    out, clock = io.StringIO(), Clock()
    bar = ProgressBar(100.0, stream=out, tty=False, every_s=30.0, clock=clock)
    for k in range(10):              # 10 updates, 10 s of wall apart
        bar.update(2.0 * k)
        clock.t += 10.0
    lines = out.getvalue().splitlines()
    assert len(lines) == 4           # at 0, 30, 60, 90 s of wall
    assert '\r' not in out.getvalue()
    bar.close()
    assert out.getvalue().splitlines()[-1].startswith('[engine] |')


def test_log_follower_reads_new_whole_lines_and_progress_times(tmp_path):
    log = tmp_path / 'speed_profile.log'
    f = LogFollower(log)
    assert f.new_lines() == []       # no file yet
    log.write_text('[INFO] [speed_profile]: progress t=1.250 s of 600.000 s\n[INFO] half')
    lines = f.new_lines()
    assert len(lines) == 1 and progress_time(lines[0]) == 1.25
    with open(log, 'a') as fh:
        fh.write(' a line\n')
    assert f.new_lines() == ['[INFO] half a line'] and progress_time('[INFO] half a line') is None
    assert progress_time('[speed_profile]: profile finished at t=600.000 s') == 600.0
