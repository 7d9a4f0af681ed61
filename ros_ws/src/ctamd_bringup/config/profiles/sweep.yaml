# The main job's default sweep: 1500 rpm, ramp to 6000 rpm, hold (simulated seconds).
segments:
  - {hold: 1500, duration: 0.16}
  - {ramp_to: 6000, duration: 0.2}
  - {hold: 6000, duration: 0.12}
