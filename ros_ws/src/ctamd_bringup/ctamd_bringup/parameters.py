"""The parameters of the bringup's nodes: the recorder and the speed-profile player.

All are read once at start-up (read-only): the recorder's bag, topics and
clock must not change under a running recording, and the player builds its
profile and timer when it starts (a bad profile is a ProfileError there).

Both default to simulated time (``use_sim_time`` true, unlike the other
nodes' shared default): without the engine YAML the player ran its whole
profile in 0.1 s of wall time and the recorder stamped wall time.
"""
from __future__ import annotations

from ctamd_runtime.schema import SHARED_ON_SIM_TIME, Param, Schema

from .recording import WINDOWED_TOPICS
from .suite import RECORDED_TOPICS


RECORDER = Schema('recorder', (
    SHARED_ON_SIM_TIME,
    Param('bag_path', '', "bag folder to create ('' = bags/run_<date-time>)"),
    Param('topics', list(RECORDED_TOPICS), 'topics to record (relative names resolve in the node namespace; /clock is left '
          'out: every message is stamped)'),
    Param('flush_interval_s', 1.0, 'wall time between flushes to disk', unit='s', lo=1e-3, hi=3600.0),
    Param('discovery_period_s', 0.05, 'wall time between looks for new publishers', unit='s', lo=1e-3, hi=60.0),
    Param('depth', 2000, 'subscription queue depth (keeps bursts lossless)', lo=1, hi=10 ** 6),
    # Windowed recording (a long run): the full-rate topics only around sampled events, decimated elsewhere.
    Param('windowed', False, 'record window_topics at full rate only in windows, decimated elsewhere (false: every '
          'topic at full rate)'),
    Param('window_topics', list(WINDOWED_TOPICS), "the topics windowed recording thins out; NAME@S: that topic only "
          "decimated, one message per S simulated seconds, windows or not (e.g. 'planned_trajectory@1.0')"),
    Param('window_every_n_events', 500, 'a window around every Nth valve event (0 = none)', lo=0, hi=10 ** 9),
    Param('window_pre_s', 5e-3, 'a window starts this long before its valve leaves its contact', unit='s',
          lo=0.0, hi=10.0),
    Param('window_post_s', 5e-3, 'a window ends this long after its valve lands', unit='s', lo=0.0, hi=10.0),
    Param('window_times', '', "fixed windows too: comma-separated START-END in simulated s, e.g. '10-10.5,300-301'"),
    Param('decimate_period_s', 0.01, 'outside windows one message per topic per this simulated time (0 = none)',
          unit='s', lo=0.0, hi=3600.0),
    Param('window_delay_s', 0.1, 'simulated time a message waits for the events that may window it', unit='s',
          lo=1e-4, hi=10.0),
))


SPEED_PROFILE = Schema('speed_profile', (
    SHARED_ON_SIM_TIME,
    Param('profile', '3000:0.1', 'YAML file, or "RPM:S" holds and "RPM~S" ramps, comma-separated (simulated s; '
          'speeds in (0, 20000] rpm)'),
    Param('trace_file', '', "drive-cycle trace: CSV of time_s,speed_rpm rows, linear between rows (non-empty: played "
          "instead of `profile`)"),
    Param('period_s', 0.001, 'simulated time between commands', unit='s', lo=1e-6, hi=10.0),
    Param('hold_after_s', 0.0, 'simulated time to keep the last speed after the profile', unit='s',
          lo=0.0, hi=1e6),
))
