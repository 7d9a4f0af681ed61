"""Fault codes (ctamd_interfaces/ActuatorState FAULT_*, the one definition) and per-valve masks."""
from __future__ import annotations

import numpy as np

from ctamd_interfaces.msg import ActuatorState

FAULT_NONE = ActuatorState.FAULT_NONE
FAULT_STUCK = ActuatorState.FAULT_STUCK
FAULT_OPEN_CIRCUIT = ActuatorState.FAULT_OPEN_CIRCUIT
FAULT_SENSOR_DROPOUT = ActuatorState.FAULT_SENSOR_DROPOUT
FAULT_OVERCURRENT_TRIP = ActuatorState.FAULT_OVERCURRENT_TRIP
# {code: name} from the FAULT_* constants ('FAULT_OPEN_CIRCUIT' -> 'open_circuit')
FAULT_NAMES = {getattr(ActuatorState, a): a[len('FAULT_'):].lower()
               for a in dir(ActuatorState) if a.startswith('FAULT_')}
FAULT_CODES = {v: k for k, v in FAULT_NAMES.items()}
# The one code reported per valve when several faults are active.
PRIORITY = (FAULT_OVERCURRENT_TRIP, FAULT_OPEN_CIRCUIT, FAULT_STUCK, FAULT_SENSOR_DROPOUT)


class FaultState:
    """Boolean masks per fault kind; several may be active on one valve."""

    def __init__(self, n: int):
        self.n = n
        self.masks = {c: np.zeros(n, dtype=bool) for c in PRIORITY}

    def clear(self, idx=slice(None)):
        for m in self.masks.values():
            m[idx] = False

    def set(self, idx, code: int):
        if code == FAULT_NONE:
            self.clear(idx)
        elif code in self.masks:
            self.masks[code][idx] = True
        else:
            raise ValueError(f'unknown fault code {code!r}; known: {FAULT_NAMES}')

    @property
    def stuck(self):
        return self.masks[FAULT_STUCK]

    @property
    def open_circuit(self):
        return self.masks[FAULT_OPEN_CIRCUIT]

    @property
    def dropout(self):
        return self.masks[FAULT_SENSOR_DROPOUT]

    @property
    def tripped(self):
        return self.masks[FAULT_OVERCURRENT_TRIP]

    def codes(self) -> np.ndarray:
        """One uint8 code per valve (highest priority active fault)."""
        out = np.zeros(self.n, dtype=np.uint8)
        for c in reversed(PRIORITY):
            out[self.masks[c]] = c
        return out


def inject(sim, valve_name: str, code: int) -> tuple[bool, str]:
    """Inject (FAULT_NONE: clear) a fault on one valve ('' = every valve) of an EngineSim:
    (success, message), the answer of a set_fault service (the sim node's and the composed engine's)."""
    try:
        sim.set_fault(valve_name or None, code)
    except (KeyError, ValueError) as e:
        return False, str(e)
    what = valve_name or 'every valve'
    return True, f'cleared faults of {what}' if code == FAULT_NONE else f'{FAULT_NAMES[code]} on {what}'
