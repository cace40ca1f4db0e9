"""Pitching axis: valve-controlled asymmetric cylinder (SPEC 2.4).

States y, v, p_1, p_2; V_1 = V_10 + A_1 y, V_2 = V_20 + A_2 (L - y):
dp_1/dt = beta_e/V_1 (q_1 - A_1 v - C_ic (p_1 - p_2)),
dp_2/dt = beta_e/V_2 (-q_2 + A_2 v + C_ic (p_1 - p_2)),
m_c dv/dt = A_1 p_1 - A_2 p_2 - B_c v - F_f(v) - F, F = F_0 + F_dist(t).
End stops at 0 and L (stiff contact). Equations: ``_kernels``; joint angle: ``linkage``.
"""
from __future__ import annotations

from drillarm_description.params import PlantParams

from ._kernels import PlantSlot
from .actuator import HydraulicAxis, common_slots


class PitchAxis(HydraulicAxis):
    """The pitch axis; external load = F_dist on the piston (N), added to the static F_0."""

    def __init__(self, params: PlantParams, period_s: float):
        c = params.pitch
        prm = PlantSlot.pack(
            **common_slots(params.fluid, params.valve, c.friction),
            A1=c.A_1, A2=c.A_2, V10=c.V_10, V20=c.V_20, G1=c.A_1, G2=c.A_2, XL=c.L,
            LEAK=c.C_ic, MASS=c.m_c, DAMP=c.B_c,
            XMIN=0.0, XMAX=c.L, KSTOP=c.stop_stiffness, CSTOP=c.stop_damping)
        super().__init__("pitch", prm, scale=1.0, load_gain=1.0, load_offset=c.F_0,
                         substeps=c.substeps, period_s=period_s, u_max=params.valve.u_max)
