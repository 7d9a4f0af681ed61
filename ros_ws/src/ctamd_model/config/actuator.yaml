# CTAMD actuator, drive and valve limits (paper Table 1; the model: docs/design.md).
# Every key is optional; missing keys take these defaults.  SI units.
actuator:
  J: 8.75e-6            # rotor inertia, kg·m² (Table 1: 8.75 kg·mm²)
  m: 0.040              # valve mass, kg
  r: 0.0129             # excenter arm radius, m
  poles: 10             # magnetic poles (θe = poles/2 · θm)
  Kt: 0.0345            # electrical torque constant, N·m/A
  Kc: 1.4               # cogging torque constant, N·m
  R: 0.0678             # winding resistance, Ω
  L: 129.0e-6           # winding inductance, H
  hump_e_deg: 90.0      # unstable cogging points bounding the stroke, ±deg el
  stop_margin_e_deg: 2.0  # seat and open stop this far beyond the humps, deg el
  cogging_shape: {kind: sinusoidal, order: 2, sign: -1}    # T_c = -Kc·sin(2θe)
  electrical_shape: {kind: sinusoidal, order: 1, sign: 1}  # T_e = Kt·I·sin(θe)
  # A measured shape instead (θe deg el → normalised torque), e.g.:
  # cogging_shape: {kind: table, angle_e_deg: [-180, -135, ...], value: [0.0, 1.0, ...]}
drive:
  bus_voltage: 24.0     # V
  current_limit: 100.0  # A peak
  topology: h_bridge    # h_bridge | asymmetric_half_bridge | single_switch
  current_sign: -1      # the sign one-sign topologies carry
  clamp_voltage: 24.0   # V, single-switch turn-off clamp
limits:
  ref_rpm: 6000.0
  t_5_95_at_ref: 3.5e-3       # s, 5–95 % lift time at ref_rpm (scales with 1/rpm)
  max_total_crank_deg: 240.0  # crank deg allowed for the whole seat→stop transition (6.67 ms at 6000 rpm)
  landing_velocity_max: 0.3   # m/s
  min_lift: 8.0e-3            # m
