"""Third-order linear ADRC baseline (SPEC 4.4; paper 4.3).

- Tracking differentiator (Han's ``fhan``, discrete time-optimal synthesis):
  v1(k+1) = v1 + h v2,  v2(k+1) = v2 + h a,  a = fhan(v1 - r, v2, r0, h0); v3 = a.
- Pure-integrator ESO with binomial gains [4w, 6w^2, 4w^3, w^4] (:class:`IntegratorESO`),
  z3' = z4 + b0 u.
- LSEF: u = (k1 (v1 - z1) + k2 (v2 - z2) + k3 (v3 - z3) - z4) / b0.

The paper's gains (k = 50, 10, 3; b0 = 80; w = 30) are run as given with u in **mA** and
the position in rad or m (SPEC 4.4). Note: with perfect disturbance cancellation the
LSEF gives the characteristic polynomial s^3 + k3 s^2 + k2 s + k1, which for (50, 10, 3)
violates Routh's condition k3 k2 > k1 (30 < 50): the nominal design is unstable; what the
plant does with it is reported by the divergence monitor (status 'unstable').
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from drillarm_msgs_py import schema
from drillarm_msgs_py.diagnostics import ControllerStatus
from drillarm_msgs_py.schema import setting

from .base import DivergenceMonitor, StepDiagnostics, check_reference, finite_measurement, safe_current
from .deadzone import DeadZoneCompensator
from .eso import IntegratorESO
from .pid import GAIN_MAX


def fhan(x1: float, x2: float, r: float, h: float) -> float:
    """Han's time-optimal synthesis function (acceleration command, units of x1 / s^2)."""
    d = r * h
    d0 = h * d
    y = x1 + h * x2
    a0 = math.sqrt(d * d + 8.0 * r * abs(y))
    if abs(y) > d0:
        a = x2 + 0.5 * (a0 - d) * math.copysign(1.0, y)
    else:
        a = x2 + y / h
    if abs(a) > d:
        return -r * math.copysign(1.0, a)
    return -r * a / d


@dataclass(frozen=True)
class ADRCParams:
    """ADRC parameters (paper: k = 50, 10, 3; b0 = 80; w = 30; SPEC 4.4). Output in gain_unit A.

    One declaration per field (drillarm_msgs_py.schema.setting): the ROS parameter ``<axis>.adrc.<field>``
    and :meth:`validate` derive from it; ``u_max`` comes from the plant model.
    """

    k1: float = setting(50.0, "Position-error gain of the ADRC law (SPEC 4.4)", unit="gain_unit/(rad or m)",
                        range=(0.0, GAIN_MAX), read_only=False)
    k2: float = setting(10.0, "Velocity-error gain of the ADRC law (SPEC 4.4)",
                        unit="gain_unit/(rad/s or m/s)",
                        range=(0.0, GAIN_MAX), read_only=False)
    k3: float = setting(3.0, "Acceleration-error gain of the ADRC law (SPEC 4.4)",
                        unit="gain_unit/(rad/s^2 or m/s^2)", range=(0.0, GAIN_MAX), read_only=False)
    b0: float = setting(80.0, "Nominal input gain of the ADRC's ESO, non-zero (SPEC 4.4)",
                        unit="(rad or m)/s^3 per gain_unit", range=(-GAIN_MAX, GAIN_MAX), read_only=False)
    w: float = setting(30.0, "Bandwidth of the ADRC's ESO (SPEC 4.4)", unit="rad/s", range=(0.0, 1e5),
                       open_low=True, read_only=False)
    r0: float = setting(10.0, "Speed factor of the tracking differentiator: max reference acceleration "
                        "(SPEC 4.4)", unit="rad/s^2 or m/s^2", range=(0.0, 1e6), open_low=True,
                        read_only=False)
    h0_periods: float = setting(10.0, "Filter factor h0 of the tracking differentiator (SPEC 4.4)",
                                unit="periods", range=(0.0, 1e4), open_low=True, read_only=False)
    gain_unit: float = setting(1e-3, "Current per unit of controller output; 1e-3: the paper's mA (SPEC 4.4)",
                               unit="A", range=(0.0, 1.0), open_low=True, read_only=False)
    u_max: float = setting(0.019, "Limit on the effective current (from the plant model, SPEC 4.4)", unit="A",
                           range=(0.0, 1.0), open_low=True)

    def validate(self, prefix: str = "adrc") -> ADRCParams:
        try:
            schema.validate(self)
        except ValueError as exc:
            raise ValueError(f"{prefix}: {exc}") from None
        if self.b0 == 0:
            raise ValueError(f"{prefix}: b0 must be finite and non-zero, got {self.b0!r}")
        return self

    def nominal_stable(self) -> bool:
        """Routh test of s^3 + k3 s^2 + k2 s + k1 (the loop with perfect cancellation)."""
        return self.k1 > 0 and self.k2 > 0 and self.k3 > 0 and self.k3 * self.k2 > self.k1


class ADRCController:
    """TD + pure-integrator ESO + LSEF (Controller protocol)."""

    preview = 0

    def __init__(self, params: ADRCParams, ts: float, deadzone: DeadZoneCompensator, valve_u_max: float,
                 max_error: float):
        self.p = params.validate()
        self.ts = float(ts)
        self.dz = deadzone
        self.valve_u_max = float(valve_u_max)
        self.eso = IntegratorESO(params.w, params.b0, ts)
        self.monitor = DivergenceMonitor(max_error)
        self.diagnostics = StepDiagnostics()
        self.reset(0.0, 0.0, 0.0)

    def reset(self, position: float, p1: float, p2: float) -> None:
        self.v1, self.v2, self.v3 = float(position), 0.0, 0.0
        self.eso.reset(float(position))
        self.u = 0.0
        self.rejected = 0
        self.monitor.reset()
        d = self.diagnostics
        d.status, d.solve_time_s, d.rejected_inputs, d.reason = ControllerStatus.OK, 0.0, 0, ""
        d.set_z(self.eso.z)

    def step(self, position: float, p1: float, p2: float, ref: np.ndarray) -> float:
        t0 = time.perf_counter()
        r = check_reference(ref, self.preview)
        p = self.p
        # tracking differentiator
        h0 = p.h0_periods * self.ts
        a = fhan(self.v1 - float(r[0]), self.v2, p.r0, h0)
        self.v1 += self.ts * self.v2
        self.v2 += self.ts * a
        self.v3 = a
        if not finite_measurement(position, p1, p2):
            self.rejected += 1
            i = safe_current(self.dz.command(self.u), self.valve_u_max)
            d = self.diagnostics
            d.status, d.rejected_inputs = ControllerStatus.REJECTED_INPUT, self.rejected
            return i
        z = self.eso.z
        v = (p.k1 * (self.v1 - z[0]) + p.k2 * (self.v2 - z[1]) + p.k3 * (self.v3 - z[2]) - z[3]) / p.b0
        lim = p.u_max / p.gain_unit
        u_units = min(max(v, -lim), lim) if math.isfinite(v) else 0.0
        self.u = u_units * p.gain_unit
        i = safe_current(self.dz.command(self.u), self.valve_u_max)
        # the ESO sees the effective current the valve gives, in controller units
        self.eso.update(float(position), self.dz.effective(i) / p.gain_unit)
        unstable = self.monitor.check(float(r[0]) - float(position), *self.eso.z)
        if unstable and not np.all(np.isfinite(self.eso.z)):
            self.eso.reset(float(position))
        d = self.diagnostics
        d.status = ControllerStatus.UNSTABLE if unstable else ControllerStatus.OK
        d.reason, d.rejected_inputs, d.u_effective_A = self.monitor.reason, self.rejected, self.u
        d.set_z(self.eso.z)
        d.solve_time_s = time.perf_counter() - t0
        return i
