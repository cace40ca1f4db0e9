# LTV-MPC, untuned (SPEC 7 "LTV-MPC (untuned)"): the same controller as pltv_mpc with a documented
# default weight set = the centre of the SPEC 4.3 PSO search box: Np 12 (of 5..20), Nc 5, Q = 6.3e12
# (geometric centre of 2e10..2e15), R = 5e4 (of 5e3..5e5), S = 1000 (of 500..1500).
# Weights act on y in rad (slew) or m (pitch) and on u, du in mA (SPEC 4.2); other values SI.
# Pitch keeps the paper's Q = 2e12 per m^2: SPEC 4.2a warns that weights balanced for rad are
# weak for m, but on this plant Q = 2e12 already tracks the cylinder to ~1e-5 m MEAE, so no
# separate pitch Q was needed (PSO may still find one).
# Friction sgn() regularisation eps (output units): 2e-2 rad/s slew (gear), 1e-2 m/s pitch: a
# ramp over about the Stribeck velocity; the sharper default v_f/10 tracked slightly worse.
# Dead zone: 'hard' (exact inverse of the identified overlap). The standstill hold must
# deliver the tiny leakage make-up flow exactly (pitch ~0.02 mA beyond the overlap); a smooth
# law leaves a residual band that swallows it and the held axis creeps (see standstill.py).
# Standstill (SPEC 4.2a, standstill.py): inside a 25 um / 25 urad window around a still reference
# the axis is held by hydraulic-force control (no position hunting); slips re-centre the force
# target with the friction model's breakaway force F_s, small offsets are nudged away.
# Delay (SPEC 4.5, delay.py): compensation on; measurement_periods is the sensor + field-bus delay
# of the installation in control periods (0 here: the shipped scenarios have no sensor delay, so
# every result is unchanged, bit for bit). Set it to the bus delay on a real arm, e.g.
# slew.delay.measurement_periods:=5; command_periods: 1 where the transport holds a command a
# period before the valve sees it (not offline). compensate: false = the delay-unaware controller.
# stuck_band (SPEC 4.5-5): a stuck axis stays stuck in the prediction over the delay while its drives
# build up less than this share of F_s. Chosen on the delay table (README "Sensor and transport delay"):
# slew 0.5 (0.25 left bolt_pattern's slew stuck short of a hole with 5 ms, 1.0 settled less tightly);
# pitch 0.25, because its loads move inside the friction band (paper_pitch's 500 N sine against
# F_s = 450 N): 0.5 made paper_pitch with 20 ms stick-slip in its holds (3.7e-4 m p-p).
# w0_delay_product (SPEC 4.5-6): the ESO bandwidth is capped at w0 (d + c) Ts <= 1 over a delay (50 rad/s
# at 20 ms; none up to 10 ms): without it paper_slew limit-cycled at 20 ms (1.5 mrad p-p).
# ROS 2 parameter-file layout: the node sees flat names such as slew.mpc.Np.
/**:
  ros__parameters:
    config_name: ltv_mpc
    kind: eso_mpc
    description: "ESO + LTV-MPC + friction feedforward, untuned default weights"
    slew:
      mpc: {Np: 12, Nc: 5, Q: 6.3e+12, R: 5.0e+4, S: 1000.0, rho: 1.0e+15, du_max: 0.005}
      eso: {w0: 100.0}
      friction: {mode: reference, eps: 2.0e-2, clip_fraction: 0.25}
      deadzone: {mode: hard, width: 1.0e-4}
      standstill: {enabled: true, window: 2.5e-5, exit_window: 6.0e-5}
      delay: {measurement_periods: 0, command_periods: 0, compensate: true, stuck_band: 0.5, w0_delay_product: 1.0}
    pitch:
      mpc: {Np: 12, Nc: 5, Q: 6.3e+12, R: 5.0e+4, S: 1000.0, rho: 1.0e+15, du_max: 0.005}
      eso: {w0: 100.0}
      friction: {mode: reference, eps: 1.0e-2, clip_fraction: 0.25}
      deadzone: {mode: hard, width: 1.0e-4}
      standstill: {enabled: true, window: 2.5e-5, exit_window: 6.0e-5}
      delay: {measurement_periods: 0, command_periods: 0, compensate: true, stuck_band: 0.25, w0_delay_product: 1.0}
