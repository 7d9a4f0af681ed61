"""CTAMD actuator physics: numpy/scipy (numba where installed), no rclpy.  See docs/design.md, part 1.

The one home of every equation of the suite: parameters and the model loader,
torque maps, the right-hand side and the RK4 sub-step (:mod:`.equations`, one
source for numpy and compiled code), inverse dynamics, lift, the 5–95 % time,
landing velocity, ohmic loss, supply energy per topology, and the limits check.
"""
from .dynamics import (InverseResult, TorqueMaps, cogging_potential, cogging_stiffness, cogging_torque,
                       electrical_torque, external_torque, inverse_current, inverse_dynamics, magnetic_energy, mechanical_energy,
                       state_derivative, torque_factor, torque_maps)
from .energy import (bus_power, coil_energy, drive_levels, duty, ohmic_increment, ohmic_loss,
                     single_switch_duty, supply_energy, supply_increment)
from .kinematics import lift, theta_e, theta_m_from_e, theta_m_from_lift, valve_velocity
from .loader import default_model_file, load_suite
from .metrics import (BIPOLAR, LIFT_LEVELS, TransitionMetrics, TransitionRecorder, check_limits, crossing,
                      current_sign, landing_velocity, lift_levels, t_5_95, transition_metrics)
from .params import (SWITCH_COUNT, TOPOLOGIES, ActuatorParams, DriveParams, SuiteParams, TransitionLimits,
                     ValveLimits)
from .shapes import ParameterError, TorqueShape

__all__ = [n for n in dir() if not n.startswith('_')]
