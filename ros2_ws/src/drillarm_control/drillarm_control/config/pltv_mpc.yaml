# PLTV-MPC: ESO + LTV-MPC with friction feedforward (SPEC 4.1-4.2), the paper's optimum
# (Np, Nc, Q, R, S) = (10, 3, 2e12, 8e4, 1100) until PSO tuning lands (SPEC 4.3).
# Weights act on y in rad (slew) or m (pitch) and on u, du in mA (SPEC 4.2). Other values SI.
# ROS 2 parameter-file layout: the node sees flat names such as slew.mpc.Np.
/**:
  ros__parameters:
    config_name: pltv_mpc
    kind: eso_mpc
    description: "ESO + LTV-MPC + friction feedforward, paper's optimum weights"
    slew:
      mpc: {Np: 10, Nc: 3, Q: 2.0e+12, R: 8.0e+4, S: 1100.0, rho: 1.0e+15, du_max: 0.005}
      eso: {w0: 100.0}
      friction: {mode: reference, eps: 0.0, clip_fraction: 0.25}
      deadzone: {mode: smooth, width: 1.0e-4}
      standstill: {enabled: true, window: 1.0e-5, exit_window: 3.0e-5, velocity: 1.0e-3, settle_periods: 20}
    pitch:
      mpc: {Np: 10, Nc: 3, Q: 2.0e+12, R: 8.0e+4, S: 1100.0, rho: 1.0e+15, du_max: 0.005}
      eso: {w0: 100.0}
      friction: {mode: reference, eps: 0.0, clip_fraction: 0.25}
      deadzone: {mode: smooth, width: 1.0e-4}
      standstill: {enabled: true, window: 5.0e-6, exit_window: 1.5e-5, velocity: 1.0e-3, settle_periods: 20}
