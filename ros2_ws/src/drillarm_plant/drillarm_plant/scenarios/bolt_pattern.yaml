# SPEC section 5: field case. Both axes visit a 5-hole pattern with dwell; the plant is off
# nominal while the controller keeps nominal values; sensor resolution and noise are on.
name: bolt_pattern
description: "5-hole bolt pattern, 3 s moves with 4 s dwell at each hole; plant off nominal, real sensors."
duration_s: 38.0
axes:
  slew:
    initial: 0.40
    moves:
      - {t0: 4.0, t1: 7.0, to: 0.80}
      - {t0: 11.0, t1: 14.0, to: 1.20}
      - {t0: 18.0, t1: 21.0, to: 1.00}
      - {t0: 25.0, t1: 28.0, to: 0.60}
      - {t0: 32.0, t1: 35.0, to: 0.40}
    load:
      - {kind: step, t: 1.0, amplitude: 1500.0}   # drill feed reaction while drilling
  pitch:
    initial: 0.040
    moves:
      - {t0: 4.0, t1: 7.0, to: 0.040}
      - {t0: 11.0, t1: 14.0, to: 0.040}
      - {t0: 18.0, t1: 21.0, to: 0.110}
      - {t0: 25.0, t1: 28.0, to: 0.110}
      - {t0: 32.0, t1: 35.0, to: 0.040}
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
