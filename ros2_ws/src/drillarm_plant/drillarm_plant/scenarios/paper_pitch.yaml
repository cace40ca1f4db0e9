# SPEC section 5: the paper's 40 s pitching case. Positions in m (cylinder displacement), load in N on the piston.
name: paper_pitch
description: "Pitch 0.020 -> 0.120 m on [2, 6] s, hold, 0.120 -> 0.060 m on [22, 25] s, hold; F_dist step at 12 s, sine from 30 s."
duration_s: 40.0
axes:
  pitch:
    initial: 0.020
    moves:
      - {t0: 2.0, t1: 6.0, to: 0.120}
      - {t0: 22.0, t1: 25.0, to: 0.060}
    load:                        # F_dist on the piston, N (added to the static load F_0)
      - {kind: step, t: 12.0, amplitude: 1000.0}
      - {kind: sine, t: 30.0, amplitude: 500.0, frequency_hz: 1.0}
