# PSO tuning case (small signal) for the slew axis, tuned together with step_slew (SPEC 4.3;
# project decision, docs/tuning/README.md). Positions in rad (gear angle), load in N m on the gear shaft.
#
# Why this file exists: step_slew (0.1 rad step) drives the valve into its current and rate
# limits, so its ITAE is a rate-limited transient that is almost the same whatever the weights,
# and errors at the 1e-6 rad level, which is what the 40 s paper_slew case measures, are
# invisible in it. Tuned on step_slew alone, PSO dropped Q (to 8.4e10) and the set came out ~25x
# worse than the untuned ltv_mpc on paper_slew (MEAE 9.7e-5 vs 3.9e-6 rad).
# This case is the small-signal precision test: a quintic move well inside the valve's speed limit
# (peak 1.875 * 0.1 / 2.2 = 0.085 rad/s, about a third of the ~0.23 rad/s full-current speed;
# peak acceleration 5.77 * 0.1 / 2.2^2 = 0.12 rad/s^2; paper_slew: 0.15 rad/s, 0.046 rad/s^2) and
# a load step during the hold (like paper_slew's +2000 N m at 16 s), in 3 s.
name: tune_slew
description: "Quintic 0.2 -> 0.3 rad on [0.2, 2.4] s, hold; +2000 N m load step at 2.6 s (PSO precision case)."
duration_s: 3.0
axes:
  slew:
    initial: 0.2
    moves:
      - {t0: 0.2, t1: 2.4, to: 0.3}
    load:
      - {kind: step, t: 2.6, amplitude: 2000.0}
