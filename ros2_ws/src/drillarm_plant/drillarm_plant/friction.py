"""Stribeck + Coulomb + viscous friction with stiction (SPEC 2.2), Python-side view.

The law lives once, in the numba kernels (``_kernels.sliding_friction`` and the stick/slip
switch in ``_kernels.advance``):

- sliding (v != 0): ``F_f(v) = [F_c + (F_s - F_c) exp(-(|v|/v_f)^alpha)] sgn(v) + k_f v``;
- stuck (v = 0): friction balances the net driving force ``F_a`` as long as
  ``|F_a| <= F_s`` (the axis stays exactly at rest, no creep); above ``F_s`` it breaks away
  in the direction of ``F_a``. A sliding axis whose velocity reaches zero sticks again
  unless ``|F_a| > F_s``. The switch is checked after every RK4 sub-step.

This is a hybrid (Karnopp-type) law without a smoothing width, so it adds no stiffness to
the ODE. Units follow the axis: N m and rad/s on the slew motor shaft, N and m/s on the piston.
"""
from __future__ import annotations

import math

from drillarm_description.params import FrictionParams

from . import _kernels as K


def sliding_friction(v: float, fp: FrictionParams) -> float:
    """Friction force (N or N m) while sliding at velocity ``v`` (v != 0; sgn(0) taken as 0)."""
    if v == 0.0:
        return 0.0
    return K.sliding_friction.py_func(v, math.copysign(1.0, v), fp.coulomb, fp.static, fp.v_stribeck,
                                      fp.alpha, fp.viscous)


def holds(net_driving_force: float, fp: FrictionParams) -> bool:
    """True if an axis at rest stays at rest under ``net_driving_force`` (|F_a| <= F_s)."""
    return abs(net_driving_force) <= fp.static
