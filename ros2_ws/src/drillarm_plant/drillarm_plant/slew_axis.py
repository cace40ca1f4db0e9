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

from . import _kernels as K
from .actuator import HydraulicAxis, base_vector


class SlewAxis(HydraulicAxis):
    """The slew axis; external load = T_w on the gear shaft (N m)."""

    def __init__(self, params: PlantParams, period_s: float):
        s = params.slew
        prm = base_vector(params.fluid, params.valve, s.friction)
        prm[K.P_A1] = prm[K.P_A2] = s.D_m
        prm[K.P_V10] = prm[K.P_V20] = s.V_mt / 2.0
        prm[K.P_G1] = prm[K.P_G2] = 0.0          # motor volumes do not change with angle
        prm[K.P_XL] = 0.0
        prm[K.P_LEAK] = s.C_im
        prm[K.P_MASS] = s.J_t
        prm[K.P_DAMP] = s.B_t
        prm[K.P_XMIN] = s.theta_min * s.n
        prm[K.P_XMAX] = s.theta_max * s.n
        prm[K.P_KSTOP] = s.stop_stiffness
        prm[K.P_CSTOP] = s.stop_damping
        super().__init__("slew", prm, scale=s.n, load_gain=1.0 / s.n, load_offset=0.0,
                         substeps=s.substeps, period_s=period_s, u_max=params.valve.u_max)
