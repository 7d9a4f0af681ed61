import pytest

from ctamd_bringup.recording import Intervals, WindowConfig, WindowedTopics, parse_windows

MS = 1_000_000          # ns


def _run(cfg, n_steps=4000, step_ns=50_000, events=()):
    """Offer actuator/state every step (20 kHz) and engine/command every 1 ms; ``events``: (at_step, start_s, end_s)
    told when the stream reaches at_step.  Returns the kept (topic, t_ns)."""
    w, kept, events = WindowedTopics(cfg), [], sorted(events)
    for k in range(n_steps):
        while events and events[0][0] == k:
            w.event(*events.pop(0)[1:])
        t = k * step_ns
        kept += [(tp, ts) for tp, ts, _ in w.offer('/actuator/state', t, b'x')]
    kept += [(tp, ts) for tp, ts, _ in w.flush()]
    return w, kept


def test_every_nth_event_opens_a_window_and_the_rest_is_decimated():
    cfg = WindowConfig(frozenset({'/actuator/state'}), every_n_events=2, pre_s=1e-3, post_s=2e-3,
                       decimate_period_s=0.01, delay_s=0.05)
    # events at 0.05 s, 0.10 s and 0.15 s of a 0.2 s stream; each told 10 ms after it landed
    evs = [(1400, 0.050, 0.060), (2200, 0.100, 0.110), (3000, 0.150, 0.160)]
    w, kept = _run(cfg, events=evs)
    times = sorted(t for _, t in kept)
    in_win = [t for t in times if 49 * MS <= t <= 62 * MS or 149 * MS <= t <= 162 * MS]
    assert len(in_win) == 2 * (13 * 20 + 1)             # full rate (50 us) over both 13 ms windows
    assert not [t for t in times if 99 * MS <= t <= 112 * MS and t % (10 * MS)]   # the 2nd event: no window
    outside = [t for t in times if t not in in_win]
    # one per 10 ms slot: the first sample after a window opens its slot
    slots = [k * 10 * MS for k in range(20) if k not in (5, 6, 15, 16)] + [62 * MS + 50_000, 162 * MS + 50_000]
    assert outside == sorted(slots)
    s = w.stats
    assert (s.events, s.windows, s.truncated) == (3, 2, 0)
    assert s.in_window + s.decimated + s.dropped == 4000 and s.in_window == len(in_win)
    assert times == sorted(set(times))                  # nothing written twice


def test_a_window_older_than_the_delay_is_truncated_and_fixed_windows_need_no_event():
    cfg = WindowConfig(frozenset({'/actuator/state'}), every_n_events=1, pre_s=0.0, post_s=0.0,
                       fixed=((0.02, 0.03),), decimate_period_s=0.0, delay_s=0.01)
    w, kept = _run(cfg, n_steps=2000, events=[(1300, 0.05, 0.06)])    # told 5 ms after landing: 10 ms delay
    times = [t for _, t in kept]
    assert w.stats.truncated == 1
    assert [t for t in times if t <= 30 * MS] == [20 * MS + k * 50_000 for k in range(201)]
    late = [t for t in times if t > 30 * MS]
    assert late == [55 * MS + k * 50_000 for k in range(101)]     # only the part not yet decided


def test_intervals_merge_and_windows_parse():
    iv = Intervals()
    for a, b in [(10, 20), (30, 40), (15, 32), (50, 60), (0, 1)]:
        iv.add(a, b)
    assert list(zip(iv.starts, iv.ends)) == [(0, 1), (10, 40), (50, 60)]
    assert 35 in iv and 45 not in iv and 60 in iv and -1 not in iv
    assert parse_windows(' 10-10.5, 300-301 ') == [(10.0, 10.5), (300.0, 301.0)]
    assert parse_windows('') == []
    for bad in ('10', '10-5', 'a-b', '-1-2'):
        with pytest.raises(ValueError):
            parse_windows(bad)


def test_a_topic_can_have_its_own_decimation_period():
    from ctamd_bringup.recording import parse_window_topics
    names, periods = parse_window_topics(['actuator/state', 'planned_trajectory@1.0', ' '])
    assert names == ['actuator/state', 'planned_trajectory'] and periods == {'planned_trajectory': 1.0}
    for bad in ('plans@x', 'plans@-1'):
        with pytest.raises(ValueError):
            parse_window_topics([bad])
    cfg = WindowConfig(frozenset({'/a', '/plans'}), every_n_events=0, decimate_period_s=0.01, delay_s=0.01,
                       periods=(('/plans', 0.1),), fixed=((0.5, 0.6),))
    w, kept = WindowedTopics(cfg), []
    for k in range(1000):                # 1 s at 1 kHz on both
        for topic in ('/a', '/plans'):
            kept += w.offer(topic, k * MS, b'')
    kept += w.flush()
    # /a: one per 10 ms slot before the window (50), all 101 in it (0.5 .. 0.6 s), then 601 ms (its slot's
    # first outside) and 610 .. 990 ms (39); /plans: one per 0.1 s, the window or not
    assert sum(t == '/a' for t, _, _ in kept) == 50 + 101 + 1 + 39 and sum(t == '/plans' for t, _, _ in kept) == 10


def test_the_header_stamp_is_read_from_the_serialized_message():
    from builtin_interfaces.msg import Time
    from ctamd_interfaces.msg import ActuatorState
    from rclpy.serialization import serialize_message

    from ctamd_bringup.stamps import first_stamp_ns as header_stamp_ns
    msg = ActuatorState()
    msg.header.stamp = Time(sec=12, nanosec=345_678_901)
    msg.valve_names = ['a', 'b']
    assert header_stamp_ns(serialize_message(msg)) == 12_345_678_901
    assert header_stamp_ns(b'\x00\x01') is None
    # the bag keeps the receipt time it was given; the windows go by the stamp
    w = WindowedTopics(WindowConfig(frozenset({'/a'}), every_n_events=0, fixed=((0.0, 1.0),), delay_s=0.001))
    assert w.offer('/a', 5 * MS, b'm', bag_ns=7 * MS) == [] and w.flush() == [('/a', 7 * MS, b'm')]
