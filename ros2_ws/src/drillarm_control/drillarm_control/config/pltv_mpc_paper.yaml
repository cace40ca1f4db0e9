# PLTV-MPC with the paper's optimum weights (SPEC 4.2): (Np, Nc, Q, R, S) = (10, 3, 2e12, 8e4, 1100)
# on both axes, everything else as the untuned ltv_mpc (ESO w0, friction feedforward, dead zone,
# standstill hold). The paper found this set by PSO on its own plant; here it is a reference point:
# the shipped pltv_mpc is the set PSO finds on this plant (docs/tuning/README.md).
# Weights act on y in rad (slew) or m (pitch) and on u, du in mA (SPEC 4.2).
# ROS 2 parameter-file layout; inherits: the values below override ltv_mpc.yaml per key.
/**:
  ros__parameters:
    config_name: pltv_mpc_paper
    inherits: ltv_mpc
    kind: eso_mpc
    description: "ESO + LTV-MPC + friction feedforward, the paper's optimum weights"
    slew:
      mpc: {Np: 10, Nc: 3, Q: 2.0e+12, R: 8.0e+4, S: 1100.0}
    pitch:
      mpc: {Np: 10, Nc: 3, Q: 2.0e+12, R: 8.0e+4, S: 1100.0}
