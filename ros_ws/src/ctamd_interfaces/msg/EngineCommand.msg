# Engine-speed command (to the sim's crank model and the driver's planner requests).
std_msgs/Header header
float64 speed_rpm           # rpm, > 0; the crank model rate-limits towards it
