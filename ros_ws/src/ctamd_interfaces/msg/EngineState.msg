# The crank, from the sim (or a real crank sensor).
std_msgs/Header header
uint64 step                 # lock-step index of this sample
float64 speed_rpm           # rpm, actual (rate-limited) engine speed
float64 speed_command_rpm   # rpm, the latest command being tracked
float64 crank_angle_deg     # deg, 0..720 over one four-stroke cycle (0 = cylinder 1 firing TDC)
uint64 cycle                # completed engine cycles since start
