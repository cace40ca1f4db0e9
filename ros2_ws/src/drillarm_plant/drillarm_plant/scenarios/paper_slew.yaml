# SPEC section 5: the paper's 40 s slewing case. Positions in rad (gear angle), load in N m on the gear shaft.
name: paper_slew
description: "Slew 0.2 -> 1.0 rad on [2, 12] s, hold, 1.0 -> 0.5 rad on [22, 30] s, hold; load step at 16 s, sine from 34 s."
duration_s: 40.0
axes:
  slew:
    initial: 0.2
    moves:                       # quintic moves q(t; t0, t1, from, to); 'from' is the previous target
      - {t0: 2.0, t1: 12.0, to: 1.0}
      - {t0: 22.0, t1: 30.0, to: 0.5}
    load:                        # external load torque T_w on the gear shaft, N m
      - {kind: step, t: 16.0, amplitude: 2000.0}
      - {kind: sine, t: 34.0, amplitude: 1000.0, frequency_hz: 0.5}
