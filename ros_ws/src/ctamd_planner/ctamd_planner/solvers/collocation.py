"""Method 'collocation': the yardstick optimum (direct collocation, CasADi + IPOPT) served as a plan.

It solves the whole planning problem at every grid node (collocation.py), from the
cached Nelder–Mead current of the problem when there is one and a generic start;
the entry is the Yardstick's (yardstick.py), so a plan served by this method and
the reference gap of every other method's plan share one solve.  Its gap is 0 by
definition.  No feasible solution found: SOLVER_FAILED with IPOPT's messages
(the collocation does not diagnose infeasibility; the Nelder–Mead method does).
"""
from __future__ import annotations

import time

from ..errors import SolverFailed
from ..yardstick import METHOD
from .registry import Solved, register
from .runs import CachedSolver


@register
class CollocationSolver(CachedSolver):
    name = METHOD
    label = 'collocation'

    def solve(self, job, guard) -> Solved:
        r = self.runs
        limit = r.cfg.reference_time_limit
        if guard.deadline is not None:
            limit = max(0.1, min(limit, guard.deadline - time.monotonic()))
        e = r.verifier.yardstick.reference(job.problem, time_limit=limit)
        r.verifier.forget(job.problem, 'nelder_mead')     # its plan now has a reference gap
        guard.check()
        if e.status != 'ok':
            raise SolverFailed(e.message)
        s = self.verified(job, e, False)
        s.plan.reference_gap = 0.0
        return s
