# SPEC section 5: PSO tuning case for the pitch axis. A move with t0 == t1 is a step.
name: step_pitch
description: "Step 0.020 -> 0.040 m at 0.2 s."
duration_s: 2.0
axes:
  pitch:
    initial: 0.020
    moves:
      - {t0: 0.2, t1: 0.2, to: 0.040}
    load: []
