"""Slewing axis: hydraulic motor + worm gear (SPEC 2.3).

States theta_m, w_m, p_1, p_2 on the motor shaft, V_1 = V_2 = V_mt / 2:
dp_1/dt = beta_e/V_1 (q_1 - D_m w_m - C_im (p_1 - p_2)),
dp_2/dt = beta_e/V_2 (-q_2 + D_m w_m + C_im (p_1 - p_2)),
J_t dw_m/dt = D_m (p_1 - p_2) - B_t w_m - T_f(w_m) - T_L, T_L = T_w / n.
Output: gear angle theta_w = theta_m / n; hard stops at theta_min, theta_max (gear) as stiff
contact on the motor shaft. Equations: ``_kernels``.
"""
from __future__ import annotations

from drillarm_description.params import PlantParams

from ._kernels import PlantSlot
from .actuator import HydraulicAxis, common_slots


class SlewAxis(HydraulicAxis):
    """The slew axis; external load = T_w on the gear shaft (N m)."""

    def __init__(self, params: PlantParams, period_s: float):
        s = params.slew
        prm = PlantSlot.pack(
            **common_slots(params.fluid, params.valve, s.friction),
            A1=s.D_m, A2=s.D_m, V10=s.V_mt / 2.0, V20=s.V_mt / 2.0,
            G1=0.0, G2=0.0, XL=0.0,                  # motor volumes do not change with angle
            LEAK=s.C_im, MASS=s.J_t, DAMP=s.B_t,
            XMIN=s.theta_min * s.n, XMAX=s.theta_max * s.n, KSTOP=s.stop_stiffness, CSTOP=s.stop_damping)
        super().__init__("slew", prm, scale=s.n, load_gain=1.0 / s.n, load_offset=0.0,
                         substeps=s.substeps, period_s=period_s, u_max=params.valve.u_max)
