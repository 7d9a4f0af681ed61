# Plant -> driver: the measured state of every valve at lock-step step `step`.
# Arrays are per valve, all of length len(valve_names), in the same order.
# header.stamp is the simulated time of the step (equals /clock).
std_msgs/Header header
uint64 step                 # lock-step index k; the driver answers with ActuatorCommand.step = k
string[] valve_names        # e.g. cyl1_intake_a
float64[] theta_m           # rad, mechanical rotor angle (0 at mid-stroke), as measured by the encoder
float64[] omega_m           # rad/s, rotor speed (from the plant's tachometer model; NaN if not measured)
float64[] current           # A, measured winding current
float64[] lift              # m, valve lift from the seat (from the encoder angle)
float64[] voltage           # V, coil voltage the drive actually applied over the last step
bool[] seated               # true while latched on the seat
bool[] at_stop              # true while latched on the open stop
uint8[] fault               # active plant fault per valve, one of the constants below
uint8 FAULT_NONE = 0
uint8 FAULT_STUCK = 1
uint8 FAULT_OPEN_CIRCUIT = 2
uint8 FAULT_SENSOR_DROPOUT = 3
uint8 FAULT_OVERCURRENT_TRIP = 4
float64[] last_impact_velocity  # m/s, |valve velocity| at the most recent landing (NaN before the first)
uint32[] impact_count       # landings so far
bool watchdog_tripped       # true while the sim holds zero volts because commands stopped arriving
