# The measured outcome of one valve transition (published by the driver).
std_msgs/Header header      # stamp: sim time at the end of the transition (landing)
builtin_interfaces/Time start   # sim time the valve left its contact
string valve_name
string valve_kind           # "intake" or "exhaust"
string direction            # "open" or "close"
string method               # plan method used
uint64 engine_cycle
float64 engine_speed_rpm    # rpm at the start of the transition
float64 crank_angle_start_deg   # deg, crank angle when the transition began
float64 t_5_95              # s, measured
float64 t_5_95_limit        # s, allowed at this speed
float64 landing_velocity    # m/s, measured impact velocity
float64 landing_velocity_limit  # m/s
float64 ohmic_loss          # J, measured integral of R*I^2 dt
float64 planned_ohmic_loss  # J, the plan's
float64 supply_energy       # J, measured integral of V*I dt (topology-aware)
float64 max_tracking_error  # m, max |reference lift - measured lift|
bool t_5_95_ok
bool landing_ok
bool within_limits          # all limits met
