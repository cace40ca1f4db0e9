"""Three-position four-way proportional valve (SPEC 2.1), Python-side view.

The equations live once, in the numba kernels (``_kernels.valve_opening``,
``_kernels.orifice_flows``, ``_kernels.sqrt_reg``); this module gives them a parameter-object
interface for analysis and tests:

- clamp: ``i = clip(i_cmd, -u_max, u_max)`` (the plant counts every clamped command);
- dead zone (overlap): ``x_v = k_v sgn(i) max(|i| - u_dz, 0)``;
- orifices: ``x_v >= 0``: ``q_1 = c_d w_v x_v sqrt(2/rho) S(p_s - p_1)``,
  ``q_2 = c_d w_v x_v sqrt(2/rho) S(p_2 - p_0)``; ``x_v < 0``: ``S(p_1 - p_0)``, ``S(p_s - p_2)``;
  ``S(dp) = dp / (dp^2 + dp_laminar^2)^(1/4)``, a signed square root made laminar (linear)
  within about ``dp_laminar`` (default 1e4 Pa) of ``dp = 0``; reverse flow is allowed.
"""
from __future__ import annotations

import math

from drillarm_description.params import FluidParams, ValveParams

from . import _kernels as K


def clamp_current(i: float, valve: ValveParams) -> tuple[float, bool]:
    """(current clamped to +-u_max in A, True if it was clamped). Refuses NaN/inf."""
    if not math.isfinite(i):
        raise ValueError(f"valve current must be finite, got {i!r}")
    if i > valve.u_max:
        return valve.u_max, True
    if i < -valve.u_max:
        return -valve.u_max, True
    return float(i), False


def spool_opening(i: float, valve: ValveParams) -> float:
    """Spool opening x_v in m for the commanded current ``i`` in A (clamp, then dead zone)."""
    return K.valve_opening.py_func(clamp_current(i, valve)[0], valve.k_v, valve.u_dz)


def flows(i: float, p1: float, p2: float, fluid: FluidParams, valve: ValveParams) -> tuple[float, float]:
    """(q_1 into chamber 1, q_2 out of chamber 2) in m^3/s at current ``i`` (A) and pressures (Pa)."""
    g = valve.orifice_coefficient(fluid) * spool_opening(i, valve)
    return K.orifice_flows.py_func(g, p1, p2, fluid.p_s, fluid.p_0, valve.dp_laminar)


def signed_sqrt(dp: float, valve: ValveParams) -> float:
    """The regularised signed square root S(dp) in sqrt(Pa) used by the orifice law."""
    return K.sqrt_reg.py_func(dp, valve.dp_laminar)
