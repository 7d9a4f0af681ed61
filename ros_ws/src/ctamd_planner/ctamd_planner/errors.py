"""Typed planner failures and the one place they become PlanTrajectory result codes.

The core raises these; the node never lets any exception escape a callback
(anything else becomes INTERNAL_ERROR).  Pattern: Nav2 planner_server.  The
codes are the generated message constants (imported when first needed, so the
core imports without a ROS environment).
"""
from __future__ import annotations


class PlannerError(Exception):
    """Base class; ``code`` is its PlanTrajectory.Response constant (see result_code)."""

    @property
    def code(self) -> int:
        return result_code(self)


class InvalidRequest(PlannerError):
    """A request field is NaN, inf, out of range or contradictory; ``field`` names it."""

    def __init__(self, message: str, field: str = ''):
        super().__init__(message)
        self.field = field


class Infeasible(PlannerError):
    """No trajectory meets the limits; ``limit`` names the binding one."""

    def __init__(self, limit: str, message: str):
        super().__init__(f'infeasible: {limit}: {message}')
        self.limit = limit


class SolverFailed(PlannerError):
    """The optimiser ended without a plan that passes validation."""


class SolveAborted(SolverFailed):
    """A solve was cancelled (shutdown) or ran past its time limit."""


def result_code(err: BaseException | None) -> int:
    """The PlanTrajectory.Response code of an outcome: None = SUCCESS, an untyped error = INTERNAL_ERROR."""
    from ctamd_interfaces.srv import PlanTrajectory
    r = PlanTrajectory.Response
    if err is None:
        return r.SUCCESS
    codes = {InvalidRequest: r.INVALID_REQUEST, Infeasible: r.INFEASIBLE, SolverFailed: r.SOLVER_FAILED}
    return next((codes[k] for k in type(err).__mro__ if k in codes), r.INTERNAL_ERROR)
