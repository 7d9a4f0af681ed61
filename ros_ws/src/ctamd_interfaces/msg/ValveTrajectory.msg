# A sampled valve transition planned for one (valve kind, direction, engine speed).
# Time starts at 0 when the valve leaves its contact; all arrays share one length.
std_msgs/Header header
string valve_kind           # "intake" or "exhaust"
string direction            # "open" (seat -> stop) or "close" (stop -> seat)
string method               # "nelder_mead", "reference" or "baseline"
string topology             # drive topology planned for: h_bridge | asymmetric_half_bridge | single_switch
float64 engine_speed_rpm    # rpm the plan is valid for
string params_digest        # hash of the model parameters and limits the plan was made with
float64 sample_period       # s, spacing of the samples
float64[] time              # s
float64[] theta_m           # rad, mechanical angle
float64[] omega_m           # rad/s
float64[] alpha_m           # rad/s^2
float64[] lift              # m
float64[] current           # A
float64[] voltage           # V, coil terminal voltage (R*I + L*dI/dt + back-EMF)
TrajectoryMetrics metrics
