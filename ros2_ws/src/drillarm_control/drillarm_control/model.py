"""Controller-side nominal model per axis (SPEC 3; paper Eqs. 16 and 24).

State ``x = [position, velocity, acceleration]`` of the controlled output (gear angle in
rad for slew, cylinder stroke in m for pitch); input ``u`` = *effective* valve current in
A, i.e. the current beyond the valve's dead zone (the dead-zone compensation u_c of
:mod:`deadzone` restores it: x_v = k_v u):

    x1' = x2,  x2' = x3,
    x3' = -a1 x2 - a2 x3 + b(p, u) u + xi(p) + f_fric + d                       (SPEC 3)

Slew (gear coordinates, V = V_mt / (4 beta_e)):
    a1 = (D_m^2 + C_im B_t) / (J_t V),   a2 = C_im / V + B_t / J_t,
    b  = D_m k_v K_q / (n J_t V),        K_q = c_d w_v sqrt((p_s - sgn(u) p_L) / rho),
    xi = 0  (the leakage is folded into a1, a2 and the friction term).
Pitch (V1 = V_10 + A_1 y, V2 = V_20 + A_2 (L - y)):
    a1 = beta_e (A_1^2/V1 + A_2^2/V2) / m_c,   a2 = B_c / m_c,
    b  = beta_e g (A_1 R_1/V1 + A_2 R_2/V2) / m_c,  g = c_d w_v k_v sqrt(2/rho),
    xi = -beta_e C_ic (A_1/V1 + A_2/V2)(p1 - p2) / m_c   (measured pressures).
The unknown parts (load, its derivative, model error) are the lumped ``d`` that the ESO
estimates as z4 (units of x3': rad/s^3 or m/s^3).

The model is built from the *nominal* :class:`drillarm_description.params.PlantParams` (the
controller keeps nominal values even when the plant is off nominal, SPEC 5).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kernels as K
from .base import check_axis


@dataclass(frozen=True)
class AxisModel:
    """Nominal third-order model of one axis; numbers in ``pv`` (layout: ``kernels.SlewModelSlot`` or
    ``kernels.PitchModelSlot``)."""

    axis: str
    """'slew' or 'pitch'."""
    pv: np.ndarray
    """Parameter vector read by the numba kernels (do not mutate)."""
    u_dz: float
    """Identified valve dead-zone half-width, A."""
    u_max: float
    """Valve current limit, A."""
    y_min: float
    """Lower output limit (hard stop), rad or m."""
    y_max: float
    """Upper output limit (hard stop), rad or m."""
    p_s: float
    """Supply pressure, Pa."""
    load_gain: float
    """d(z4)/d(load) in steady state: z4 = load_gain * load (rad/s^3 per N m of T_w, or
    m/s^3 per N/s of dF/dt for pitch, see :meth:`load_to_disturbance`)."""

    # --- scalar evaluations (python API; the controllers use the kernels directly) ----------
    def a1(self, y: float = 0.0) -> float:
        """a1 (1/s^2); depends on the stroke for pitch."""
        return float(K.model_a1(self.pv, float(y)))

    def a2(self) -> float:
        """a2 (1/s)."""
        return float(K.model_a2(self.pv))

    def b(self, y: float, p1: float, p2: float, u: float) -> float:
        """Input gain (x3' units per A of effective current); sgn(u) picks the orifice pair."""
        return float(K.model_b(self.pv, float(y), float(p1), float(p2), float(u)))

    def xi(self, y: float, p1: float, p2: float) -> float:
        """Known pressure term of x3' (pitch leakage; 0 for slew)."""
        return float(K.model_xi(self.pv, float(y), float(p1), float(p2)))

    def f3(self, x: np.ndarray, u: float, p1: float, p2: float, dist: float = 0.0,
           friction_at_state: bool = False) -> float:
        """Right-hand side of x3' (SPEC 3) with lumped disturbance ``dist``."""
        return float(K.model_f3(self.pv, float(x[0]), float(x[1]), float(x[2]), float(u), float(p1),
                                float(p2), float(dist), bool(friction_at_state)))

    def friction_term(self, v: float, a: float) -> float:
        """Friction as a known disturbance in x3' units at output velocity v and accel a (SPEC 3)."""
        return float(K.friction_accel_term(self.pv, float(v), float(a)))

    def friction_force(self, v: float) -> float:
        """Regularised friction T_f(n v) (N m, motor shaft) or F_f(v) (N) at output velocity v."""
        return float(K.friction_value(self.pv, self.pv[K.ModelSlot.F_N] * float(v)))

    def load_to_disturbance(self, load: float, load_rate: float = 0.0) -> float:
        """The lumped disturbance d (x3' units) that an external load produces in this model.

        slew (T_w on the gear shaft, T_L = T_w / n): d = -(C_im/(n J_t V)) T_L - T_L'/(n J_t)
        pitch (F_dist on the piston):                d = -F_dist' / m_c
        Used to check the ESO's z4 against the plant's true load (SPEC 4.1).
        """
        pv = self.pv
        if self.axis == "slew":
            ms = K.ModelSlot
            t_l = load / pv[ms.F_N]
            return float(-pv[ms.F_LEAK] * t_l - pv[ms.F_INVJ] * load_rate / pv[ms.F_N])
        return float(-load_rate / pv[K.PitchModelSlot.M])

    def velocity_gain(self, y: float, p1: float, p2: float, u: float) -> float:
        """Steady-state output velocity per A of effective current, b / a1 (m/s/A or rad/s/A)."""
        return self.b(y, p1, p2, u) / self.a1(y)


def build_model(axis: str, plant_params=None, friction_eps: float | None = None) -> AxisModel:
    """Nominal model of ``axis`` from ``plant_params`` (default: the SPEC's nominal plant).

    ``friction_eps`` is the regularisation velocity of sgn() in the friction law, in the
    *output* units (rad/s at the gear, m/s at the piston); default v_f / 10 of the axis.
    """
    check_axis(axis)
    if plant_params is None:
        from drillarm_description.params import PlantParams

        plant_params = PlantParams()
    plant_params.validate()
    fl, va = plant_params.fluid, plant_params.valve
    if axis == "slew":
        s = plant_params.slew
        jt, bt = s.J_t, s.B_t
        v = s.V_mt / (4.0 * fl.beta_e)
        fr = s.friction
        n_fr = s.n
        f_leak = s.C_im / (s.n * jt * v)
        layout = K.SlewModelSlot
        model = {"KIND": K.SLEW_KIND,
                 "A1": (s.D_m ** 2 + s.C_im * bt) / (jt * v),
                 "A2": s.C_im / v + bt / jt,
                 # b = D_m k_v K_q / (n J_t V) with K_q = c_d w_v sqrt((p_s - sgn(u) p_L)/rho)
                 "BQ": s.D_m * va.k_v * va.c_d * va.w_v / math.sqrt(fl.rho) / (s.n * jt * v),
                 "PS": fl.p_s, "DM": s.D_m,
                 "F_N": n_fr, "F_INVJ": 1.0 / jt, "F_LEAK": f_leak}
        y_min, y_max = s.theta_min, s.theta_max
        load_gain = -f_leak / s.n
    else:
        p = plant_params.pitch
        fr = p.friction
        n_fr = 1.0
        layout = K.PitchModelSlot
        model = {"KIND": K.PITCH_KIND, "BETA": fl.beta_e, "A1": p.A_1, "A2": p.A_2, "V10": p.V_10,
                 "V20": p.V_20, "L": p.L, "M": p.m_c, "BC": p.B_c, "CIC": p.C_ic,
                 "G": va.c_d * va.w_v * va.k_v * math.sqrt(2.0 / fl.rho), "PS": fl.p_s, "P0": fl.p_0,
                 "F_N": n_fr, "F_INVJ": 1.0 / p.m_c, "F_LEAK": 0.0}
        y_min, y_max = 0.0, p.L
        load_gain = 0.0
    eps_out = (fr.v_stribeck / n_fr) / 10.0 if friction_eps is None else float(friction_eps)
    if not (math.isfinite(eps_out) and eps_out > 0):
        raise ValueError(f"friction_eps must be a finite velocity > 0, got {friction_eps!r}")
    pv = layout.pack(**model, F_C=fr.coulomb, F_S=fr.static, F_VF=fr.v_stribeck, F_ALPHA=fr.alpha,
                     F_KF=fr.viscous,
                     F_EPS=eps_out * n_fr)     # kernels evaluate T_f on the friction shaft
    pv.setflags(write=False)
    return AxisModel(axis=axis, pv=pv, u_dz=va.u_dz, u_max=va.u_max, y_min=y_min, y_max=y_max,
                     p_s=fl.p_s, load_gain=load_gain)


def equilibrium_pressures(axis: str, plant_params=None, y: float | None = None) -> tuple[float, float]:
    """Chamber pressures (Pa) at rest with balanced valve flows, for tests and resets.

    slew: p1 = p2 = p_s / 2 (no load); pitch: A1 p1 - A2 p2 = F_0 with q1/q2 = A1/A2.
    """
    check_axis(axis)
    if plant_params is None:
        from drillarm_description.params import PlantParams

        plant_params = PlantParams()
    ps = plant_params.fluid.p_s
    if axis == "slew":
        return ps / 2.0, ps / 2.0
    p = plant_params.pitch
    r = (p.A_1 / p.A_2) ** 2
    p2 = (p.A_1 * ps - p.F_0) / (p.A_1 * r + p.A_2)
    return ps - r * p2, p2
