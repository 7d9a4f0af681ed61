"""Method 'baseline': the cubic-in-time (constant-torque BLDC) trajectory; cheap, never cached."""
from __future__ import annotations

from ..baseline import baseline_trajectory
from ..errors import Infeasible
from ..phase_plane import Problem
from ..plan import Plan
from .registry import Solved, Solver, register


def baseline_plan(prob: Problem) -> Plan:
    """The baseline of ``prob``; Infeasible naming the first drive or time limit it breaks."""
    t, th, om, al, cur, volt, _res, _T = baseline_trajectory(prob)
    plan = Plan('baseline', prob, t, th, om, al, cur, volt)
    m = plan.metrics()
    dr = prob.suite.drive
    if dr.unipolar and m['current_sign'] == 2:
        raise Infeasible('current_sign', f'the cubic baseline needs current of both signs; the {dr.topology} '
                         'carries one')
    if m['peak_current'] > dr.current_limit:
        raise Infeasible('current_limit', f'the baseline needs {m["peak_current"]:.1f} A, the limit is '
                         f'{dr.current_limit:g} A')
    if m['peak_voltage'] > dr.bus_voltage:
        raise Infeasible('bus_voltage', f'the baseline needs {m["peak_voltage"]:.1f} V, the bus gives '
                         f'{dr.bus_voltage:g} V')
    if m['duration'] > prob.total_time_limit:
        raise Infeasible('total_time', f'the baseline takes {m["duration"] * 1e3:.3g} ms, '
                         f'{prob.total_time_limit * 1e3:.3g} ms allowed')
    return plan


@register
class BaselineSolver(Solver):
    name = 'baseline'

    def lookup(self, job) -> Solved:
        return Solved(baseline_plan(job.problem), self.name, False)

    def solve(self, job, guard) -> Solved:
        return self.lookup(job)
