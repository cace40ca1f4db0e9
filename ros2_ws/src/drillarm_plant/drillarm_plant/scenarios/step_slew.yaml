# SPEC section 5: PSO tuning case for the slew axis. A move with t0 == t1 is a step.
name: step_slew
description: "Step 0.2 -> 0.3 rad at 0.2 s."
duration_s: 3.0
axes:
  slew:
    initial: 0.2
    moves:
      - {t0: 0.2, t1: 0.2, to: 0.3}
    load: []
