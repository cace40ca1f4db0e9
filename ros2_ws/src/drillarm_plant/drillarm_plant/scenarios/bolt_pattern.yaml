# SPEC section 5: field case. Both axes visit a 5-hole pattern with dwell; the plant is off
# nominal while the controller keeps nominal values; sensor resolution and noise are on.
name: bolt_pattern
description: "5-hole bolt pattern and back: 4 s moves (peak slew speed 0.19 rad/s, inside the 0.23 rad/s of full current), 4 s dwell at each hole; plant off nominal, real sensors."
duration_s: 44.0
axes:
  slew:                          # holes at 0.4, 0.8, 1.2, 1.0, 0.6 rad, then back to 0.4
    initial: 0.40
    moves:
      - {t0: 4.0, t1: 8.0, to: 0.80}
      - {t0: 12.0, t1: 16.0, to: 1.20}
      - {t0: 20.0, t1: 24.0, to: 1.00}
      - {t0: 28.0, t1: 32.0, to: 0.60}
      - {t0: 36.0, t1: 40.0, to: 0.40}
    load:
      - {kind: step, t: 1.0, amplitude: 1500.0}   # drill feed reaction while drilling
  pitch:                         # lower row (0.040 m) for holes 1-3, upper row (0.110 m) for 4-5
    initial: 0.040
    moves:
      - {t0: 20.0, t1: 24.0, to: 0.110}
      - {t0: 36.0, t1: 40.0, to: 0.040}
    load:
      - {kind: step, t: 1.0, amplitude: 800.0}
plant:                           # scale factors on the nominal plant (controller keeps nominal)
  J_t_scale: 1.20
  beta_e_scale: 0.85
  friction_scale: 1.30
  dead_zone_scale: 1.50
sensors:                         # overrides of drillarm_plant.sensors.SensorParams
  encoder_bits: 20
  displacement_resolution_m: 1.0e-6
  encoder_noise_rad: 2.0e-6
  displacement_noise_m: 1.0e-6
  pressure_noise_pa: 2.0e4
  pressure_full_scale_pa: 25.0e6  # transducers 0..25 MPa (SPEC 2.6)
