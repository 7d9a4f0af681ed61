# Metrics of one planned (or measured) valve transition, seat->stop or stop->seat.
float64 ohmic_loss          # J, integral of R*I^2 dt
float64 supply_energy       # J, energy drawn from the bus by the chosen topology (clamp losses included)
float64 t_5_95              # s, time from 5 % to 95 % of full lift
float64 duration            # s, whole transition time (seat to stop)
float64 landing_velocity    # m/s, |valve velocity| at contact
float64 peak_current        # A, max |I|
float64 peak_voltage        # V, max |V|
int8 current_sign           # +1 or -1 (one sign), 0 (no current), 2 (both signs)
uint8 switches_needed       # 4 (H-bridge, bipolar current) or 1 (one current sign)
uint32 evaluations          # objective evaluations of the optimiser (0 if none)
float64 solve_wall_time     # s, optimiser wall time (0 if served from cache)
float64 reference_gap       # fraction, (E - E_reference)/E_reference; NaN if not known
float64 t_5_95_limit        # s, the allowed 5-95 % time at this engine speed
float64 duration_limit      # s, the allowed whole-transition time at this engine speed
