# PID baseline (SPEC 4.4): the paper's gains Kp 40, Ki 10, Kd 2, run as given with e in
# rad (slew) or m (pitch) and u in mA (gain_unit 1e-3 A).
/**:
  ros__parameters:
    config_name: pid
    kind: pid
    description: "PID, paper gains (u in mA)"
    slew:
      pid: {Kp: 40.0, Ki: 10.0, Kd: 2.0, gain_unit: 1.0e-3, tau_d: 0.005}
      deadzone: {mode: hard, width: 1.0e-4}
      monitor: {max_error: 0.0}
    pitch:
      pid: {Kp: 40.0, Ki: 10.0, Kd: 2.0, gain_unit: 1.0e-3, tau_d: 0.005}
      deadzone: {mode: hard, width: 1.0e-4}
      monitor: {max_error: 0.0}
