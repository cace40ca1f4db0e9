"""PID baseline (SPEC 4.4; paper 4.3): u = Kp e + Ki int e dt + Kd de/dt.

The paper gives no units; the gains are run as given with e in rad (slew) or m (pitch)
and u in **mA** (``gain_unit`` = 1e-3 A), the SPEC's reading. The derivative acts on the
error through a first-order filter (time constant ``tau_d``, s) so that a reference step
does not produce a one-sample spike. Anti-windup: conditional integration - the integral
is frozen while the output saturates and the error would push it further - plus clamping
of the integral state to what can saturate the output alone.

The valve dead zone is compensated like for every controller here (paper Eq. 6:
x_v = k_v (u + u_c)), with the same :class:`DeadZoneCompensator`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from drillarm_msgs_py import schema
from drillarm_msgs_py.diagnostics import ControllerStatus
from drillarm_msgs_py.schema import setting

from .base import DivergenceMonitor, StepDiagnostics, check_reference, finite_measurement, safe_current
from .deadzone import DeadZoneCompensator

GAIN_MAX = 1e9
"""Upper end of the baseline gain ranges (the tuner searches up to 1e6 for PID, 1e7 for ADRC k1)."""


@dataclass(frozen=True)
class PIDParams:
    """PID gains (paper: 40, 10, 2) and limits (SPEC 4.4). Units: output gain_unit A per rad or m.

    One declaration per field (drillarm_msgs_py.schema.setting): the ROS parameter ``<axis>.pid.<field>``
    and :meth:`validate` derive from it; ``u_max`` comes from the plant model.
    """

    Kp: float = setting(40.0, "Proportional gain of the PID baseline (SPEC 4.4)", unit="gain_unit/(rad or m)",
                        range=(0.0, GAIN_MAX), read_only=False)
    Ki: float = setting(10.0, "Integral gain of the PID baseline (SPEC 4.4)", unit="gain_unit/(rad s or m s)",
                        range=(0.0, GAIN_MAX), read_only=False)
    Kd: float = setting(2.0, "Derivative gain of the PID baseline (SPEC 4.4)",
                        unit="gain_unit/(rad/s or m/s)",
                        range=(0.0, GAIN_MAX), read_only=False)
    gain_unit: float = setting(1e-3, "Current per unit of controller output; 1e-3: the paper's mA (SPEC 4.4)",
                               unit="A", range=(0.0, 1.0), open_low=True, read_only=False)
    tau_d: float = setting(0.005, "Time constant of the derivative filter of the PID baseline (SPEC 4.4)",
                           unit="s", range=(0.0, 10.0), open_low=True, read_only=False)
    u_max: float = setting(0.019, "Limit on the effective current (from the plant model, SPEC 4.4)", unit="A",
                           range=(0.0, 1.0), open_low=True)

    def validate(self, prefix: str = "pid") -> PIDParams:
        try:
            schema.validate(self)
        except ValueError as exc:
            raise ValueError(f"{prefix}: {exc}") from None
        return self


class PIDController:
    """Discrete PID with filtered derivative and anti-windup (Controller protocol)."""

    preview = 0

    def __init__(self, params: PIDParams, ts: float, deadzone: DeadZoneCompensator, valve_u_max: float,
                 max_error: float):
        self.p = params.validate()
        self.ts = float(ts)
        self.dz = deadzone
        self.valve_u_max = float(valve_u_max)
        self.monitor = DivergenceMonitor(max_error)
        self.diagnostics = StepDiagnostics()
        self.reset(0.0, 0.0, 0.0)

    def reset(self, position: float, p1: float, p2: float) -> None:
        self.integral = 0.0
        self.d_filt = 0.0
        self.e_prev: float | None = None
        self.u = 0.0
        self.rejected = 0
        self.monitor.reset()
        d = self.diagnostics
        d.status, d.solve_time_s, d.rejected_inputs, d.reason = ControllerStatus.OK, 0.0, 0, ""

    def step(self, position: float, p1: float, p2: float, ref: np.ndarray) -> float:
        t0 = time.perf_counter()
        r = check_reference(ref, self.preview)
        if not finite_measurement(position, p1, p2):
            self.rejected += 1
            i = safe_current(self.dz.command(self.u), self.valve_u_max)
            d = self.diagnostics
            d.status, d.rejected_inputs = ControllerStatus.REJECTED_INPUT, self.rejected
            return i
        p = self.p
        e = float(r[0]) - float(position)
        if self.e_prev is None:
            self.e_prev = e
        a = self.ts / (p.tau_d + self.ts)
        self.d_filt += a * ((e - self.e_prev) / self.ts - self.d_filt)
        self.e_prev = e
        lim = p.u_max / p.gain_unit
        v = p.Kp * e + p.Ki * self.integral + p.Kd * self.d_filt
        saturating = (v > lim and e > 0) or (v < -lim and e < 0)
        if not saturating:
            self.integral += e * self.ts
            if p.Ki > 0:
                ib = 2.0 * lim / p.Ki
                self.integral = min(max(self.integral, -ib), ib)
            v = p.Kp * e + p.Ki * self.integral + p.Kd * self.d_filt
        self.u = min(max(v, -lim), lim) * p.gain_unit
        unstable = self.monitor.check(e, self.integral, self.d_filt)
        i = safe_current(self.dz.command(self.u), self.valve_u_max)
        d = self.diagnostics
        d.status = ControllerStatus.UNSTABLE if unstable else ControllerStatus.OK
        d.reason, d.rejected_inputs, d.u_effective_A = self.monitor.reason, self.rejected, self.u
        d.solve_time_s = time.perf_counter() - t0
        return i
