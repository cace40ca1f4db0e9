"""What an axis may be asked to do: speed and acceleration limits, in-position tolerance (SPEC 4.6).

The speed limit comes from the valve at full current with a margin: the no-load speed at
``u_max`` (SPEC 4.6, from the orifice law of SPEC 2.1 with the load-free chamber pressures)
times ``SPEED_MARGIN``, so a trajectory at the limit still leaves the controller current to
correct errors and carry a load. The acceleration limit reaches that speed in
``ACCEL_TIME_S``. Both are parameters (``<axis>.motion.*``); these are their defaults.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from drillarm_description.params import PlantParams
from drillarm_msgs_py.schema import setting

from .trajectory import AxisLimits

SPEED_MARGIN = 0.8
"""Fraction of the no-load full-current speed a trajectory may use."""
ACCEL_TIME_S = 0.5
"""The default acceleration limit reaches the speed limit in this time, s."""


def full_current_speed(axis: str, params: PlantParams | None = None) -> float:
    """No-load speed at full current, rad/s (slew, gear shaft) or m/s (pitch, stroke) (SPEC 4.6).

    Orifice flow at the full opening ``x = k_v (u_max - u_dz)``: ``q = c_d w_v x sqrt(2 dp / rho)``.
    Slew (symmetric motor): each orifice drops ``p_s / 2``, ``w = q / (D_m n)``. Pitch (areas
    ``A_1 > A_2``): with no load the chamber pressures balance the areas, ``p_1 A_1 = p_2 A_2``;
    the slower direction counts (extension: ``p_1 = p_s / (1 + (A_1/A_2)^3)``,
    ``v = q(p_s - p_1) / A_1``; retraction: ``p_1 = p_s / (A_1/A_2 + (A_2/A_1)^2)``,
    ``v = q(p_1) / A_1``). Friction, leakage and load make the real speed lower: the margin covers them.
    """
    p = params or PlantParams()
    v, f = p.valve, p.fluid
    c = v.c_d * v.w_v * v.k_v * (v.u_max - v.u_dz) * math.sqrt(2.0 / f.rho)
    if axis == "slew":
        return c * math.sqrt(0.5 * f.p_s) / (p.slew.D_m * p.slew.n)
    a1, a2 = p.pitch.A_1, p.pitch.A_2
    p1_ext = f.p_s / (1.0 + (a1 / a2) ** 3)
    v_ext = c * math.sqrt(f.p_s - p1_ext) / a1
    p1_ret = f.p_s / (a1 / a2 + (a2 / a1) ** 2)
    v_ret = c * math.sqrt(p1_ret) / a1
    return min(v_ext, v_ret)


@dataclass(frozen=True)
class MotionSettings:
    """Motion limits and in-position tolerance of one axis: the parameters ``<axis>.motion.<field>``."""

    max_velocity: float = setting(0.2, "speed limit of trajectories and goals (default: SPEED_MARGIN x the "
                                  "no-load speed at full current)", unit="rad/s (slew), m/s (pitch)",
                                  range=(1e-6, 10.0),
                                  read_only=False)
    max_acceleration: float = setting(0.4, "acceleration limit of trajectories and goals (default: the speed "
                                      "limit in ACCEL_TIME_S)", unit="rad/s^2, m/s^2", range=(1e-6, 100.0),
                                      read_only=False)
    position_tolerance: float = setting(1e-3, "in position: the measured position within this of the last "
                                        "point once the trajectory has ended; also the largest mismatch "
                                        "between a trajectory's first point and the reference that is not a "
                                        "step", unit="rad, m", range=(1e-7, 1.0), read_only=False)
    settle_time_s: float = setting(0.1, "in position only after the error stayed within the tolerance this "
                                   "long", unit="s", range=(0.0, 60.0), read_only=False)


def default_motion(axis: str, params: PlantParams | None = None) -> MotionSettings:
    """The defaults of an axis (see the module docstring)."""
    v = SPEED_MARGIN * full_current_speed(axis, params)
    return MotionSettings(max_velocity=v, max_acceleration=v / ACCEL_TIME_S)


def axis_limits(axis: str, motion: MotionSettings, params: PlantParams | None = None) -> AxisLimits:
    """Position range (the hard stops, SPEC 2.3 / 2.4) and the motion limits of ``axis``."""
    p = params or PlantParams()
    lo, hi = (p.slew.theta_min, p.slew.theta_max) if axis == "slew" else (0.0, p.pitch.L)
    return AxisLimits(float(lo), float(hi), motion.max_velocity, motion.max_acceleration)
