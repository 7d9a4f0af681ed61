"""Solvers by method name (as Nav2's planner server picks its planner plugins by id).

Adding a method = a Solver subclass with a ``name``, decorated with ``@register``
(and imported by ``solvers/__init__.py``); nothing else dispatches on the name.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from ..plan import Plan


@dataclass
class Solved:
    """A verified plan for one job's problem (any sample rate)."""

    plan: Plan
    method: str                   # method that made it (may be 'reference' as a fallback)
    from_cache: bool
    note: str = ''


class Solver(ABC):
    """One method: ``lookup`` answers at once (cache, or a cheap method) or gives None; ``solve`` blocks.

    Both raise the typed errors of errors.py.  ``runs`` is the shared Runs
    (cache, settings, the optimiser runs every method builds on).
    """

    name = ''

    def __init__(self, runs):
        self.runs = runs

    @abstractmethod
    def lookup(self, job) -> Solved | None:
        """The answer without a solve, or None."""

    @abstractmethod
    def solve(self, job, guard) -> Solved:
        """The answer of a solve (blocking; ``guard`` stops it on cancel or deadline)."""


SOLVERS: dict[str, type[Solver]] = {}


def register(cls: type[Solver]) -> type[Solver]:
    if not cls.name or cls.name in SOLVERS:
        raise ValueError(f'solver name {cls.name!r} is empty or registered twice')
    SOLVERS[cls.name] = cls
    return cls
