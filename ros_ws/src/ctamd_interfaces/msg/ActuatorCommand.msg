# Driver -> plant: the coil voltage demand of every valve for the step after `step`.
# In lock-step mode the sim integrates from step k to k+1 only after it gets
# the command with step = k; a command with another step index is rejected.
std_msgs/Header header
uint64 step                 # the ActuatorState.step this command answers
string[] valve_names        # same order as ActuatorState.valve_names
float64[] voltage           # V, demanded coil voltage (clamped by the drive to its bus/topology)
