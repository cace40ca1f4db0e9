# PSO robustness case for the slew axis, tuned together with step_slew and tune_slew (project
# decision, docs/tuning/README.md): the precision case tune_slew run on the field plant of
# bolt_pattern (off nominal while the controller keeps its nominal model; sensor resolution and
# noise on). Positions in rad (gear angle).
#
# Why this file exists: tuned on the nominal, noise-free cases alone, PSO drove Q/R to the top of
# the SPEC 4.3 box (slew Q/R 5.6e9, pitch 1.9e11 in rad or m and mA); that set is the most
# accurate on paper_slew but with bolt_pattern's 2 urad / 1 um position noise it falls into a
# rate-saturated ~30 Hz limit cycle of +-20 mA (slew 0.8 mrad, pitch 0.2 mm). The noise, not the
# plant mismatch, triggers it (each scale factor alone, noise-free: no limit cycle). Scored here,
# such a set has 5-12x the ITAE of the untuned ltv_mpc on this case.
name: tune_slew_field
description: "Quintic 0.2 -> 0.3 rad on [0.2, 2.4] s, hold; +2000 N m load step at 2.6 s (PSO precision case; bolt_pattern's off-nominal plant and real sensors)."
duration_s: 3.0
axes:
  slew:
    initial: 0.2
    moves:
      - {t0: 0.2, t1: 2.4, to: 0.3}
    load:
      - {kind: step, t: 2.6, amplitude: 2000.0}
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
