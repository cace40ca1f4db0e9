# PROVISIONAL until the PSO run lands: the paper's optimum on top of ltv_mpc.
/**:
  ros__parameters:
    config_name: pltv_mpc
    inherits: ltv_mpc
    kind: eso_mpc
    description: "PROVISIONAL"
    slew:
      mpc: {Np: 10, Nc: 3, Q: 2.0e+12, R: 8.0e+4, S: 1100.0}
    pitch:
      mpc: {Np: 10, Nc: 3, Q: 2.0e+12, R: 8.0e+4, S: 1100.0}
