# Third-order linear ADRC baseline (SPEC 4.4): the paper's k = (50, 10, 3), b0 = 80,
# w = 30 rad/s, run as given with u in mA and the position in rad or m.
/**:
  ros__parameters:
    config_name: adrc
    kind: adrc
    description: "ADRC, paper gains (u in mA)"
    slew:
      adrc: {k1: 50.0, k2: 10.0, k3: 3.0, b0: 80.0, w: 30.0, r0: 10.0, h0_periods: 10.0, gain_unit: 1.0e-3}
      deadzone: {mode: hard, width: 1.0e-4}
      monitor: {max_error: 0.0}
    pitch:
      adrc: {k1: 50.0, k2: 10.0, k3: 3.0, b0: 80.0, w: 30.0, r0: 10.0, h0_periods: 10.0, gain_unit: 1.0e-3}
      deadzone: {mode: hard, width: 1.0e-4}
      monitor: {max_error: 0.0}
