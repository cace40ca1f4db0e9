"""Generic valve-controlled actuator: state, parameter vector and period integration.

The equations are in ``_kernels`` (module docstring there); this class holds one axis's
state vector and parameter vector and calls the kernel once per control period. The axis
modules (``slew_axis``, ``pitch_axis``) build the parameter vector from the SPEC
parameters and convert between actuator coordinates (motor shaft / piston) and the
controlled output (gear angle / stroke).
"""
from __future__ import annotations

import math

import numpy as np
from drillarm_description.params import FluidParams, FrictionParams, ValveParams

from . import _kernels as K
from ._kernels import PlantSlot, PlantStateSlot

RK4_STABILITY_LIMIT = 2.5
"""Largest |lambda| h accepted for any fast linear mode (RK4's real-axis limit is 2.785)."""


def common_slots(fluid: FluidParams, valve: ValveParams, friction: FrictionParams) -> dict[str, float]:
    """The fluid, valve and friction slots of :data:`PlantSlot` (the axis modules add the rest)."""
    return {"BETA": fluid.beta_e, "PS": fluid.p_s, "P0": fluid.p_0, "KQ": valve.orifice_coefficient(fluid),
            "KV": valve.k_v, "UDZ": valve.u_dz, "DPL": valve.dp_laminar, "FC": friction.coulomb,
            "FS": friction.static, "VF": friction.v_stribeck, "ALPHA": friction.alpha, "KF": friction.viscous}


class HydraulicAxis:
    """One axis in actuator coordinates x (output = x / ``scale``).

    ``load_gain``/``load_offset`` map the scenario's external load to the actuator load
    F_L = load_offset + load_gain * external (slew: T_w / n; pitch: F_0 + F_dist).
    """

    def __init__(self, name: str, prm: np.ndarray, scale: float, load_gain: float, load_offset: float,
                 substeps: int, period_s: float, u_max: float):
        self.name = name
        self.prm = prm
        self.scale = scale
        self.load_gain = load_gain
        self.load_offset = load_offset
        self.substeps = int(substeps)
        self.h = period_s / self.substeps
        self.u_max = u_max
        self.state = K.new_state(0.0, 0.0, 0.0)
        self._check_step()

    # --- set-up -------------------------------------------------------------------------
    def _check_step(self) -> None:
        """Refuse a sub-step too long for the fast linear modes (hydraulic, stop contact, orifice)."""
        p = self.prm
        m = p[PlantSlot.MASS]
        v_min = min(p[PlantSlot.V10], p[PlantSlot.V20])
        # stiffest hydraulic spring
        k_h = p[PlantSlot.BETA] * (p[PlantSlot.A1] ** 2 + p[PlantSlot.A2] ** 2) / v_min
        c, k = p[PlantSlot.CSTOP] + p[PlantSlot.DAMP], p[PlantSlot.KSTOP] + k_h
        disc = c * c - 4.0 * k * m
        contact = (c + math.sqrt(disc)) / (2 * m) if disc > 0 else math.sqrt(k / m)
        g_max = p[PlantSlot.KQ] * p[PlantSlot.KV] * self.u_max
        laminar = p[PlantSlot.BETA] / v_min * (g_max / math.sqrt(p[PlantSlot.DPL]) + p[PlantSlot.LEAK])
        for what, lam in (("hydraulic/end-stop mode", contact), ("laminar orifice mode", laminar)):
            if lam * self.h > RK4_STABILITY_LIMIT:
                raise ValueError(
                    f"{self.name}: sub-step h = {self.h:.3g} s is too long for the {what} "
                    f"(|lambda| = {lam:.4g} 1/s, |lambda| h = {lam * self.h:.3g} > {RK4_STABILITY_LIMIT}); "
                    "raise substeps")

    def actuator_load(self, external: float | np.ndarray) -> float | np.ndarray:
        """F_L on the actuator (N or N m on the motor shaft) for the scenario's external load."""
        return self.load_offset + self.load_gain * external

    def equilibrium_pressures(self, load: float) -> tuple[float, float]:
        """Pressures (p_1, p_2) in Pa of the rest state holding actuator load ``load`` (SPEC 5).

        Friction carries nothing; the hydraulic force balances the load, A_1 p_1 - A_2 p_2 = F_L.
        1. If a rest state with the valve closed exists, it is used: no leakage flow needs
           p_1 = p_2 = p, so (A_1 - A_2) p = F_L. For the asymmetric cylinder p = F_L/(A_1 - A_2)
           (2.49 MPa for F_0 = 2000 N); for the motor (A_1 = A_2) only at F_L = 0, where the
           level is free and (p_s + p_0)/2 is taken. The plant then stays exactly at rest
           with zero current.
        2. Otherwise (motor holding a load): the valve-null state, both metering edges
           seeing the same drop, p_s - p_1 = p_2 - p_0, so
           p_1 = (F_L + A_2 (p_s + p_0)) / (A_1 + A_2), p_2 = p_s + p_0 - p_1. It is a rest
           state with the valve opened just past the dead zone to feed the leakage.
        """
        p = self.prm
        a1, a2, ps, p0 = p[PlantSlot.A1], p[PlantSlot.A2], p[PlantSlot.PS], p[PlantSlot.P0]
        if a1 != a2 and p0 <= load / (a1 - a2) <= ps:
            p1 = p2 = load / (a1 - a2)
        elif a1 == a2 and load == 0.0:
            p1 = p2 = 0.5 * (ps + p0)
        else:
            p1 = (load + a2 * (ps + p0)) / (a1 + a2)
            p2 = ps + p0 - p1
        if not (p0 <= p1 <= ps and p0 <= p2 <= ps):
            raise ValueError(f"{self.name}: initial load {load:.6g} cannot be held with supply "
                             f"p_s = {ps:.6g} Pa (p_1 = {p1:.6g}, p_2 = {p2:.6g} Pa)")
        return p1, p2

    def reset(self, position: float, load: float) -> None:
        """At rest (stuck) at output ``position`` with equilibrium pressures for actuator ``load``."""
        x0 = position * self.scale
        lo, hi = self.prm[PlantSlot.XMIN], self.prm[PlantSlot.XMAX]
        if not (lo <= x0 <= hi):
            raise ValueError(f"{self.name}: initial position {position!r} outside the stops "
                             f"[{lo / self.scale:.6g}, {hi / self.scale:.6g}]")
        p1, p2 = self.equilibrium_pressures(load)
        self.state[:] = K.new_state(x0, p1, p2)   # in place: Plant keeps a reference to the vector

    # --- run ----------------------------------------------------------------------------
    def advance(self, current: float, load0: float, load1: float) -> None:
        """One control period with the (clamped) ``current`` held; actuator loads at its ends."""
        K.advance(self.state, self.prm, current, load0, load1, self.substeps, self.h)

    def outputs(self) -> tuple[float, float, float, float]:
        """(position, velocity, p_1, p_2) in output units (rad or m, rad/s or m/s, Pa), read at once:
        the same values as the properties below, for the plant's per-period truth and sample."""
        x, v, p1, p2, _ = self.state.tolist()
        return x / self.scale, v / self.scale, p1, p2

    @property
    def position(self) -> float:
        """Output position: gear angle in rad (slew) or stroke in m (pitch)."""
        return float(self.state[PlantStateSlot.X]) / self.scale

    @property
    def velocity(self) -> float:
        """Output velocity, rad/s or m/s."""
        return float(self.state[PlantStateSlot.V]) / self.scale

    @property
    def p1(self) -> float:
        """Chamber-1 pressure, Pa."""
        return float(self.state[PlantStateSlot.P1])

    @property
    def p2(self) -> float:
        """Chamber-2 pressure, Pa."""
        return float(self.state[PlantStateSlot.P2])

    @property
    def stuck(self) -> bool:
        """True while friction holds the axis at rest."""
        return bool(self.state[PlantStateSlot.MODE] == 0.0)
