"""The planning methods, one module each, registered by name (see registry.py)."""
from .registry import SOLVERS, Solved, Solver, register
from . import nelder_mead, reference, collocation, baseline  # noqa: E402,F401 - importing registers them (in this order)

METHODS = tuple(SOLVERS)

__all__ = ['METHODS', 'SOLVERS', 'Solved', 'Solver', 'register']
