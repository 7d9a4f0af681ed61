import pytest

from ctamd_bringup.profile import ProfileError, SpeedProfile


def test_holds_ramps_and_steps():
    p = SpeedProfile.parse('1500:0.2,6000~0.3,6000:0.1,3000:0.1')
    assert p.duration == pytest.approx(0.7)
    assert p.speed(0.1) == 1500
    assert p.speed(0.35) == pytest.approx(3750)   # half-way up the ramp
    assert p.speed(0.55) == 6000
    assert p.speed(0.65) == 3000                  # a step down
    assert p.speed(5.0) == 3000                   # holds the last speed
    assert p.speeds() == [1500, 6000, 3000]
    assert SpeedProfile.parse(str(p)).segments == p.segments


def test_yaml_profile(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('segments:\n  - {hold: 1500, duration: 0.1}\n  - {ramp_to: 3000, duration: 0.1}\n')
    p = SpeedProfile.load(str(f))
    assert p.speed(0.15) == pytest.approx(2250)


@pytest.mark.parametrize('text', ['', '6000~0.1', '1500:0', '1500:-1', 'nan:0.1', '0:0.1',
                                  '1500;0.1', 'abc:1', '99999:0.1'])
def test_bad_profiles_are_rejected(text):
    with pytest.raises(ProfileError):
        SpeedProfile.parse(text)


def test_bad_yaml_profiles(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('segments:\n  - {hold: 1500}\n')
    with pytest.raises(ProfileError, match='segment 0'):
        SpeedProfile.load(str(f))
    with pytest.raises(ProfileError, match='cannot read'):
        SpeedProfile.load(str(tmp_path / 'missing.yaml'))


def test_playback_refuses_time_jumps():
    """Issue 12 item 17: one foreign /clock message at t = 1e6 s must not end the profile."""
    from ctamd_bringup.profile import Playback, TimeJump
    play = Playback(SpeedProfile.parse('3000:0.1'), hold_after_s=0.0, period_s=0.001)
    assert play.advance(5.0) == 0.0                       # time starts at the first tick
    assert play.advance(5.05) == pytest.approx(0.05)
    with pytest.raises(TimeJump, match='forward'):
        play.advance(1e6)                                 # the foreign clock
    assert not play.finished
    assert play.advance(5.051) == pytest.approx(0.051)    # the real clock goes on
    with pytest.raises(TimeJump, match='back'):
        play.advance(1.0)
    assert play.advance(5.101) == pytest.approx(0.101) and play.finished
    assert play.jumps == 2


def test_a_step_of_many_periods_is_still_a_step():
    from ctamd_bringup.profile import Playback
    play = Playback(SpeedProfile.parse('3000:1'), hold_after_s=0.0, period_s=0.001)
    play.advance(0.0)
    assert play.advance(0.05) == pytest.approx(0.05)      # a slow /clock, 50 periods: no jump
