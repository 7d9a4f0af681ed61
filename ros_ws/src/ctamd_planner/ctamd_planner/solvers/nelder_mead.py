"""Method 'nelder_mead': the node's default, a warm-started Nelder–Mead run per speed.

When it finds no feasible plan the reference optimum decides (if
``confirm_with_reference``): feasible there means SOLVER_FAILED (served as the
reference plan when ``fallback_to_reference``), infeasible there means
INFEASIBLE with the diagnosed binding limit.
"""
from __future__ import annotations

from ..cache import Entry
from ..errors import SolverFailed
from .registry import Solved, register
from .runs import CachedSolver


@register
class NelderMeadSolver(CachedSolver):
    name = 'nelder_mead'
    label = 'Nelder–Mead'

    def failed(self, job, e: Entry, from_cache: bool) -> Solved:
        r = self.runs
        prob = job.problem
        ref = r.final(r.cache.get(prob, 'reference'))
        if r.cfg.fallback_to_reference and ref is not None and ref.status == 'ok':
            plan = r.verifier.plan(prob, 'reference', ref, r.cache.key(prob, 'reference'))
            if plan is not None:
                return Solved(plan, 'reference', from_cache, f'fallback: {e.message}')
        raise SolverFailed(e.message)

    def solve(self, job, guard) -> Solved:
        r = self.runs
        prob = job.problem
        nm, fresh = r.nelder_mead(prob, guard)
        if nm.status == 'ok':
            return self.verified(job, nm, not fresh)
        # Nelder–Mead failed: is the problem infeasible, or did the heuristic miss?
        ref = r.reference(prob, nm, guard) if r.cfg.confirm_with_reference else None
        if ref is not None and ref.status == 'ok':
            nm.status = 'solver_failed'
            nm.message += f'; the reference optimum is feasible ({ref.loss:.4g} J)'
            r.cache.put(prob, self.name, nm)
            return self.from_entry(job, nm, False)
        raise self.infeasible(job, nm, nm, ref, guard)
