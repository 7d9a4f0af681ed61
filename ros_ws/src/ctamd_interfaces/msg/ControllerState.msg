# Driver tracking state per valve (after ros2_controllers' controller_state):
# reference, feedback and error at control step `step`.
std_msgs/Header header
uint64 step
string[] valve_names
float64[] reference_lift        # m
float64[] feedback_lift         # m (observer estimate)
float64[] error_lift            # m, reference - feedback
float64[] reference_velocity    # m/s
float64[] feedback_velocity     # m/s (observer estimate)
float64[] reference_current     # A
float64[] feedback_current      # A (measured)
float64[] output_voltage        # V, command sent
uint8[] mode                    # per valve, one of the constants below
uint8 MODE_LATCHED_CLOSED = 0
uint8 MODE_OPENING = 1
uint8 MODE_LATCHED_OPEN = 2
uint8 MODE_CLOSING = 3
uint8 MODE_FAULT = 4
uint8 MODE_DISABLED = 5
