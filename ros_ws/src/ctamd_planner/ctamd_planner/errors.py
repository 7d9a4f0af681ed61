"""Typed planner failures, mapped by the node to PlanTrajectory response codes.

The core raises these; the node never lets any exception escape a callback
(anything else becomes INTERNAL_ERROR).  Pattern: Nav2 planner_server.
"""
from __future__ import annotations


class PlannerError(Exception):
    """Base class; ``code`` is the PlanTrajectory.srv constant."""

    code = 4  # INTERNAL_ERROR


class InvalidRequest(PlannerError):
    """A request field is NaN, inf, out of range or contradictory."""

    code = 1


class Infeasible(PlannerError):
    """No trajectory meets the limits; ``limit`` names the binding one."""

    code = 2

    def __init__(self, limit: str, message: str):
        super().__init__(f'infeasible: {limit}: {message}')
        self.limit = limit


class SolverFailed(PlannerError):
    """The optimiser ended without a plan that passes validation."""

    code = 3


SUCCESS = 0
INVALID_REQUEST = InvalidRequest.code
INFEASIBLE = Infeasible.code
SOLVER_FAILED = SolverFailed.code
INTERNAL_ERROR = PlannerError.code
