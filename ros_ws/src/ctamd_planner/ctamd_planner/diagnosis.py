"""Why no plan exists: the binding limit of a problem no method could solve.

Nelder–Mead is a heuristic, so its failure alone does not prove infeasibility:
the reference optimum (SLSQP on 8× more degrees of freedom, started from the
Nelder–Mead result, time-limited) confirms it.  If the request tightens a drive
limit (bus voltage, current limit, landing limit, topology, gas force) and the
node's nominal problem at that speed is feasible, the tightened override is the
binding limit ("bus_voltage" for a bus too low for the speed); otherwise it is
the requirement the best plan misses (e.g. "total_time" above the feasible
speed range), with the drive limits the best plan already saturates named.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .cache import Entry
from .phase_plane import PhaseGrid

# override → the limit it tightens, in the order blamed when several are tightened
TIGHTENED_LIMIT = {'bus_voltage': 'bus_voltage', 'current_limit': 'current_limit',
                   'landing_velocity_max': 'landing_velocity', 'topology': 'current_sign',
                   'gas_force_peak': 'gas_force'}


def diagnose(job, nm: Entry, ref: Entry | None, nominal_feasible: Callable[[], bool],
             confirm_with_reference: bool) -> tuple[str, str]:
    """(binding limit, message) for ``job``; ``nominal_feasible()`` (called only for a request
    that tightens a limit) tells whether the node's own problem at this speed has a plan."""
    prob = job.problem
    best = ref if ref is not None and ref.current is not None else nm
    prof = PhaseGrid(prob).evaluate(best.current) if best.current is not None else None
    worst, v = prof.worst() if prof is not None else ('stall', math.inf)
    how = 'the reference optimum' if best is ref else 'Nelder–Mead'
    miss = 'the valve stalls before the far hump' if worst == 'stall' else f'exceeds {worst} by {100 * v:.2g} %'
    checked = '' if ref is not None else (' (not confirmed by the reference optimum)'
                                          if confirm_with_reference else '')
    if job.tightened and nominal_feasible():
        names = [TIGHTENED_LIMIT[t] for t in job.tightened]
        limit = worst if worst in names else names[0]
        name = next(t for t in job.tightened if TIGHTENED_LIMIT[t] == limit)
        val = dict(job.overrides)[name]
        node = job.nominal.suite
        nominal_val = {'bus_voltage': node.drive.bus_voltage, 'current_limit': node.drive.current_limit,
                       'landing_velocity_max': node.limits.landing_velocity_max,
                       'topology': node.drive.topology, 'gas_force_peak': 0.0}[name]
        return limit, (f'{name} {val} is too {"low" if name != "gas_force_peak" else "high"} for '
                       f'{job.rpm:g} rpm: the plan meets every limit with the node\'s {name} '
                       f'{nominal_val}, but with {val} the best plan of {how} {miss}{checked}')
    if worst == 'stall':
        return 'current_limit', f'the valve cannot be moved over its hump within the drive limits{checked}'
    dr = prob.suite.drive
    active = []
    if prof is not None:
        if float(np.max(np.abs(prof.current))) >= 0.98 * dr.current_limit:
            active.append(f'current_limit ({dr.current_limit:g} A)')
        if prof.violations.get('bus_voltage', -1.0) >= -0.05:
            active.append(f'bus_voltage ({dr.bus_voltage:g} V)')
    what = {'t_5_95': f'5-95 % time ({prob.t_5_95_limit * 1e3:.3g} ms allowed)',
            'total_time': f'whole-transition time ({prob.total_time_limit * 1e3:.3g} ms allowed)'}.get(worst, worst)
    return worst, (f'no plan meets the {what} at {job.rpm:g} rpm: {how} exceeds it by {100 * v:.2g} %'
                   + (f'; drive limits saturated: {", ".join(active)}' if active else '') + checked)
