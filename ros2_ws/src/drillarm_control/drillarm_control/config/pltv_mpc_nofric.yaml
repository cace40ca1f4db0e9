# PLTV-MPC without friction compensation (SPEC 7, Tables 4-5): pltv_mpc (the PSO-tuned set) with
# exactly one change, friction.mode = off on both axes: no friction feedforward (the ESO alone
# absorbs friction) and no breakaway force F_s for the standstill hold (no slip re-centring, no
# nudges). Everything else, the tuned weights included, is inherited from pltv_mpc.yaml.
# ROS 2 parameter-file layout; inherits: the values below override pltv_mpc.yaml per key.
/**:
  ros__parameters:
    config_name: pltv_mpc_nofric
    inherits: pltv_mpc
    kind: eso_mpc
    description: "PLTV-MPC without friction feedforward (SPEC 7 ablation)"
    slew:
      friction: {mode: "off"}
    pitch:
      friction: {mode: "off"}
