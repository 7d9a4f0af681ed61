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

from .suite import RECORDED_TOPICS


RECORDER = Schema('recorder', (
    SHARED_ON_SIM_TIME,
    Param('bag_path', '', "bag folder to create ('' = bags/run_<date-time>)"),
    Param('topics', list(RECORDED_TOPICS), 'topics to record (relative names resolve in the node namespace; /clock is left '
          'out: every message is stamped)'),
    Param('flush_interval_s', 1.0, 'wall time between flushes to disk', unit='s', lo=1e-3, hi=3600.0),
    Param('discovery_period_s', 0.05, 'wall time between looks for new publishers', unit='s', lo=1e-3, hi=60.0),
    Param('depth', 2000, 'subscription queue depth (keeps bursts lossless)', lo=1, hi=10 ** 6),
))


SPEED_PROFILE = Schema('speed_profile', (
    SHARED_ON_SIM_TIME,
    Param('profile', '3000:0.1', 'YAML file, or "RPM:S" holds and "RPM~S" ramps, comma-separated (simulated s; '
          'speeds in (0, 20000] rpm)'),
    Param('period_s', 0.001, 'simulated time between commands', unit='s', lo=1e-6, hi=10.0),
    Param('hold_after_s', 0.0, 'simulated time to keep the last speed after the profile', unit='s',
          lo=0.0, hi=1e6),
))
