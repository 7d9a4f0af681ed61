"""CTAMD plant and crank emulator (no rclpy here; the ROS wiring is sim_node.py)."""
from .engine_sim import Energy, EngineSim, ImpactEvent, Measurement, TrueState, default_model_file, load_suite
from .faults import (FAULT_NONE, FAULT_OPEN_CIRCUIT, FAULT_OVERCURRENT_TRIP, FAULT_SENSOR_DROPOUT,
                     FAULT_STUCK)
from .valves import ValveLayout

__all__ = ['EngineSim', 'Measurement', 'ImpactEvent', 'TrueState', 'Energy', 'ValveLayout',
           'default_model_file', 'load_suite', 'FAULT_NONE', 'FAULT_STUCK', 'FAULT_OPEN_CIRCUIT',
           'FAULT_SENSOR_DROPOUT', 'FAULT_OVERCURRENT_TRIP']
