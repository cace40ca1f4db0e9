# PSO tuning case (small signal) for the pitch axis, tuned together with step_pitch (SPEC 4.3;
# project decision, docs/tuning/README.md). Positions in m (cylinder displacement), load in N on the piston.
#
# Why this file exists: step_pitch (20 mm step) saturates the valve, so its ITAE is dominated by
# a rate-limited transient that hides the micrometre-level errors the 40 s paper_pitch case
# measures (see tune_slew.yaml for what step-only tuning did on the slew axis).
# This case is the small-signal precision test: a quintic move well inside the valve's speed limit
# (peak 1.875 * 0.04 / 1.8 = 0.042 m/s, about 30 % of the ~0.14 m/s full-current speed;
# paper_pitch: 0.047 m/s) and a disturbance-force step during the hold (like paper_pitch's
# +1000 N at 12 s), in 3 s.
name: tune_pitch
description: "Quintic 0.020 -> 0.060 m on [0.2, 2.0] s, hold; +1000 N F_dist step at 2.4 s (PSO precision case)."
duration_s: 3.0
axes:
  pitch:
    initial: 0.020
    moves:
      - {t0: 0.2, t1: 2.0, to: 0.060}
    load:
      - {kind: step, t: 2.4, amplitude: 1000.0}
