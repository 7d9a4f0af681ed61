"""Method 'reference': the SLSQP reference optimum, started from the Nelder–Mead plan."""
from __future__ import annotations

from ..errors import SolverFailed
from .registry import Solved, register
from .runs import CachedSolver


@register
class ReferenceSolver(CachedSolver):
    name = 'reference'
    label = 'reference'

    def solve(self, job, guard) -> Solved:
        r = self.runs
        nm, _ = r.nelder_mead(job.problem, guard)
        ref = r.reference(job.problem, nm, guard)
        if ref is None:
            raise SolverFailed(f'the reference solve did not finish within {r.cfg.reference_time_limit:g} s')
        if ref.status == 'ok':
            return self.verified(job, ref, False)
        if ref.status == 'solver_failed':
            raise SolverFailed(ref.message)
        raise self.infeasible(job, ref, nm, ref, guard)
