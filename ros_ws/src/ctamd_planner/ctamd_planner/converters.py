"""Message ↔ core: PlanTrajectory request → PlanRequest, served plan → ValveTrajectory, Answer → response."""
from __future__ import annotations

import array

import numpy as np

from ctamd_interfaces.msg import ValveTrajectory

from .frontend import Answer
from .request import PlanRequest
from .service import Served
from .verify import SAMPLED

METRICS = ('ohmic_loss', 'supply_energy', 't_5_95', 'duration', 'landing_velocity', 'peak_current',
           'peak_voltage', 'solve_wall_time', 'reference_gap', 't_5_95_limit', 'duration_limit')
UINT32_MAX = 2 ** 32 - 1


def plan_request(msg) -> PlanRequest:
    """The validated PlanRequest of a PlanTrajectory request (InvalidRequest names a bad field)."""
    return PlanRequest.from_fields(msg)


def _as_array(a) -> array.array:
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return out


def fill_trajectory(tr: ValveTrajectory, served: Served, stamp) -> ValveTrajectory:
    """Write a served plan (samples, labels, TrajectoryMetrics) into ``tr``."""
    job, s, m = served.job, served.samples, served.metrics
    tr.header.stamp = stamp
    tr.valve_kind, tr.direction, tr.method = job.valve_kind, job.direction, served.solved.method
    tr.topology = job.problem.suite.drive.topology
    tr.engine_speed_rpm = float(job.rpm)
    tr.params_digest = job.problem.suite.digest()
    tr.sample_period = float(s['sample_period'])
    for k in SAMPLED:
        setattr(tr, k, _as_array(s[k]))
    mt = tr.metrics
    for k in METRICS:
        setattr(mt, k, float(m[k]))
    mt.current_sign = int(m['current_sign'])
    mt.switches_needed = int(m['switches_needed'])
    mt.evaluations = max(0, min(int(m['evaluations']), UINT32_MAX))
    return tr


def trajectory_msg(served: Served, stamp) -> ValveTrajectory:
    return fill_trajectory(ValveTrajectory(), served, stamp)


def fill_response(resp, answer: Answer):
    """Code, message, cache and provisional flags of an Answer; no trajectory unless it succeeded."""
    resp.code, resp.message, resp.from_cache = int(answer.code), answer.message, answer.from_cache
    resp.provisional = answer.served is not None and answer.served.provisional
    if answer.served is None:
        resp.from_cache = False
        resp.trajectory = ValveTrajectory()
    return resp
