"""CTAMD actuator physics: pure numpy/scipy, no rclpy.  See docs/design.md, part 1."""
from .dynamics import (InverseResult, cogging_potential, cogging_stiffness, cogging_torque,
                       electrical_torque, inverse_current, inverse_dynamics, mechanical_energy,
                       state_derivative, torque_factor)
from .kinematics import lift, theta_e, theta_m_from_e, theta_m_from_lift, valve_velocity
from .metrics import (BIPOLAR, TransitionMetrics, crossing_time, current_sign, ohmic_loss,
                      supply_energy, t_5_95, transition_metrics)
from .params import (SWITCH_COUNT, TOPOLOGIES, ActuatorParams, DriveParams, SuiteParams,
                     ValveLimits)
from .shapes import ParameterError, TorqueShape

__all__ = [n for n in dir() if not n.startswith('_')]
