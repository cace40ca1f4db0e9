"""Numba kernels: the plant's equations (SPEC 2.1-2.4), written once, for both axes.

Both axes are the same valve-controlled actuator in their own coordinate ``x`` (motor angle
theta_m in rad for slew, piston displacement y in m for pitch), velocity ``v``:

    V_1 = V_10 + G_1 x,   V_2 = V_20 + G_2 (X_L - x)         (motor: G_1 = G_2 = 0)
    dp_1/dt = beta_e / V_1 (q_1 - A_1 v - C (p_1 - p_2))
    dp_2/dt = beta_e / V_2 (-q_2 + A_2 v + C (p_1 - p_2))
    M dv/dt = A_1 p_1 - A_2 p_2 - B v - F_f(v) - F_L(t) + F_stop(x, v)

Slew (SPEC 2.3): A_1 = A_2 = D_m, V_10 = V_20 = V_mt/2, M = J_t, B = B_t, F_L = T_w / n.
Pitch (SPEC 2.4): A_1, A_2, V_10 + A_1 y, V_20 + A_2 (L - y), M = m_c, B = B_c, F_L = F_0 + F_dist.

Valve (SPEC 2.1): x_v = k_v sgn(i) max(|i| - u_dz, 0) (``i`` already clamped to +-u_max);
x_v >= 0: q_1 = g S(p_s - p_1), q_2 = g S(p_2 - p_0); x_v < 0: q_1 = g S(p_1 - p_0),
q_2 = g S(p_s - p_2), with g = c_d w_v sqrt(2/rho) x_v and the regularised signed root
S(dp) = dp / (dp^2 + dp_lam^2)^(1/4) (laminar below ~dp_lam, reverse flow allowed).

Friction (SPEC 2.2), a hybrid stick/slip (Karnopp-type) law, exact at rest:
- sliding in direction s = +-1: F_f = [F_c + (F_s - F_c) exp(-(|v|/v_f)^alpha)] s + k_f v;
- stuck (mode 0): v = 0 and dx/dt = dv/dt = 0 (friction balances the net driving force);
- after each RK4 sub-step: a stuck axis breaks away when the net driving force at v = 0,
  F_a = A_1 p_1 - A_2 p_2 - F_L + F_stop, exceeds F_s in magnitude (direction sgn F_a);
  a sliding axis whose velocity reached or crossed zero is set to v = 0 and either sticks
  (|F_a| <= F_s) or slides on in direction sgn F_a.
No smoothing width, so no stiffness from friction: RK4 stays stable at any sub-step count
that resolves the hydraulic and contact modes.

End stops: stiff spring-damper contact beyond x_min / x_max that only pushes.

State vector: :data:`PlantStateSlot` (x, v, p_1, p_2, friction mode). Parameter vector:
:data:`PlantSlot`, one layout for both axes, filled by name with ``PlantSlot.pack`` in the axis
modules (SPEC 2.3, 2.4).
No fastmath: results are IEEE-deterministic run to run.
"""
from __future__ import annotations

import math

import numpy as np
from drillarm_description.slots import SlotLayout
from numba import njit

PlantSlot = SlotLayout.define("PlantSlot", [(0, (
    ("BETA", "beta_e, effective bulk modulus, Pa (SPEC 2.3, 2.4)"),
    ("PS", "p_s, supply pressure, Pa (SPEC 2.1)"),
    ("P0", "p_0, tank pressure, Pa (SPEC 2.1)"),
    ("KQ", "c_d w_v sqrt(2/rho), orifice coefficient (q = KQ x_v S(dp)), m^2/(s sqrt(Pa)) (SPEC 2.1)"),
    ("KV", "k_v, spool opening per A, m/A (SPEC 2.1)"),
    ("UDZ", "u_dz, valve dead-zone half-width, A (SPEC 2.1)"),
    ("DPL", "dp_lam, laminar width of the regularised root S(dp), Pa (SPEC 2.1)"),
    ("A1", "A_1: piston area, m^2 (pitch); D_m, displacement, m^3/rad (slew) (SPEC 2.3, 2.4)"),
    ("A2", "A_2: annulus area, m^2 (pitch); D_m, m^3/rad (slew)"),
    ("V10", "V_10, chamber-1 volume at x = 0, m^3 (slew: V_mt / 2)"),
    ("V20", "V_20, chamber-2 volume at x = X_L, m^3 (slew: V_mt / 2)"),
    ("G1", "dV_1/dx, m^2 (pitch: A_1; slew: 0)"),
    ("G2", "-dV_2/dx, m^2 (pitch: A_2; slew: 0)"),
    ("XL", "X_L, x at which V_2 = V_20, m (pitch: L; slew: 0)"),
    ("LEAK", "C, internal leakage coefficient C_ic or C_im, m^3/(s Pa)"),
    ("MASS", "M, moving mass m_c in kg (pitch) or inertia J_t in kg m^2 (slew)"),
    ("DAMP", "B, viscous damping B_c in N s/m (pitch) or B_t in N m s/rad (slew)"),
    ("FC", "F_c, Coulomb friction, N or N m (SPEC 2.2)"),
    ("FS", "F_s, static friction (stiction), N or N m (SPEC 2.2)"),
    ("VF", "v_f, Stribeck velocity, m/s or rad/s (SPEC 2.2)"),
    ("ALPHA", "alpha_f, Stribeck exponent, 1 (SPEC 2.2)"),
    ("KF", "k_f, viscous friction coefficient, N s/m or N m s/rad (SPEC 2.2)"),
    ("XMIN", "lower end stop, m or rad (motor shaft)"),
    ("XMAX", "upper end stop, m or rad (motor shaft)"),
    ("KSTOP", "end-stop contact stiffness, N/m or N m/rad"),
    ("CSTOP", "end-stop contact damping, N s/m or N m s/rad"),
))], module=__name__, summary="Parameter vector ``prm`` of the actuator kernels (both axes, "
                              "actuator coordinate x: motor angle for slew, piston stroke for pitch).")

PlantStateSlot = SlotLayout.define("PlantStateSlot", [(0, (
    ("X", "x: motor angle theta_m in rad (slew) or piston stroke y in m (pitch)"),
    ("V", "v = dx/dt, rad/s or m/s"),
    ("P1", "p_1, chamber-1 pressure, Pa"),
    ("P2", "p_2, chamber-2 pressure, Pa"),
    ("MODE", "friction mode: 0 stuck, +1 / -1 sliding direction (SPEC 2.2)"),
))], module=__name__, summary="State vector of one actuator (float64).")


@njit(cache=True)
def sqrt_reg(dp, dp_lam):
    """Regularised signed square root S(dp) = dp / (dp^2 + dp_lam^2)^(1/4), sqrt(Pa)."""
    return dp / math.sqrt(math.sqrt(dp * dp + dp_lam * dp_lam))


@njit(cache=True)
def valve_opening(i, k_v, u_dz):
    """Spool opening x_v = k_v sgn(i) max(|i| - u_dz, 0), m (i in A, already clamped)."""
    a = abs(i) - u_dz
    if a <= 0.0:
        return 0.0
    return k_v * a if i > 0.0 else -k_v * a


@njit(cache=True)
def orifice_flows(g, p1, p2, p_s, p_0, dp_lam):
    """(q_1 into chamber 1, q_2 out of chamber 2), m^3/s, for g = c_d w_v sqrt(2/rho) x_v."""
    if g >= 0.0:
        return g * sqrt_reg(p_s - p1, dp_lam), g * sqrt_reg(p2 - p_0, dp_lam)
    return g * sqrt_reg(p1 - p_0, dp_lam), g * sqrt_reg(p_s - p2, dp_lam)


@njit(cache=True)
def sliding_friction(v, direction, f_c, f_s, v_f, alpha, k_f):
    """Stribeck friction while sliding in ``direction`` (+-1): [F_c + (F_s-F_c) e^-(|v|/v_f)^a] s + k_f v."""
    return (f_c + (f_s - f_c) * math.exp(-((abs(v) / v_f) ** alpha))) * direction + k_f * v


@njit(cache=True)
def stop_force(x, v, prm):
    """End-stop contact force (pushes only), N or N m."""
    if x > prm[PlantSlot.XMAX]:
        return min(0.0, -prm[PlantSlot.KSTOP] * (x - prm[PlantSlot.XMAX]) - prm[PlantSlot.CSTOP] * v)
    if x < prm[PlantSlot.XMIN]:
        return max(0.0, prm[PlantSlot.KSTOP] * (prm[PlantSlot.XMIN] - x) - prm[PlantSlot.CSTOP] * v)
    return 0.0


@njit(cache=True)
def driving_force(x, v, p1, p2, load, prm):
    """Net force on the moving part except friction: A_1 p_1 - A_2 p_2 - B v - F_L + F_stop."""
    return (prm[PlantSlot.A1] * p1 - prm[PlantSlot.A2] * p2 - prm[PlantSlot.DAMP] * v - load
            + stop_force(x, v, prm))


@njit(cache=True)
def derivatives(x, v, p1, p2, mode, g, load, prm):
    """Right-hand side (dx, dv, dp_1, dp_2) of the actuator ODE (module docstring)."""
    v1 = prm[PlantSlot.V10] + prm[PlantSlot.G1] * x
    v2 = prm[PlantSlot.V20] + prm[PlantSlot.G2] * (prm[PlantSlot.XL] - x)
    q1, q2 = orifice_flows(g, p1, p2, prm[PlantSlot.PS], prm[PlantSlot.P0], prm[PlantSlot.DPL])
    leak = prm[PlantSlot.LEAK] * (p1 - p2)
    if mode == 0.0:
        v = 0.0
    dp1 = prm[PlantSlot.BETA] / v1 * (q1 - prm[PlantSlot.A1] * v - leak)
    dp2 = prm[PlantSlot.BETA] / v2 * (-q2 + prm[PlantSlot.A2] * v + leak)
    if mode == 0.0:
        return 0.0, 0.0, dp1, dp2
    ff = sliding_friction(v, mode, prm[PlantSlot.FC], prm[PlantSlot.FS], prm[PlantSlot.VF],
                          prm[PlantSlot.ALPHA], prm[PlantSlot.KF])
    return v, (driving_force(x, v, p1, p2, load, prm) - ff) / prm[PlantSlot.MASS], dp1, dp2


@njit(cache=True)
def advance(state, prm, current, load0, load1, n_sub, h):
    """Integrate one control period in place: ``n_sub`` RK4 steps of ``h`` s, current held (ZOH).

    ``current`` is the clamped valve current (A); the load F_L goes linearly from ``load0``
    (start of period) to ``load1`` (end). ``state`` = [x, v, p_1, p_2, mode].
    """
    x = state[PlantStateSlot.X]
    v = state[PlantStateSlot.V]
    p1 = state[PlantStateSlot.P1]
    p2 = state[PlantStateSlot.P2]
    mode = state[PlantStateSlot.MODE]
    g = prm[PlantSlot.KQ] * valve_opening(current, prm[PlantSlot.KV], prm[PlantSlot.UDZ])
    dl = (load1 - load0) / n_sub
    hh = 0.5 * h
    for j in range(n_sub):
        la = load0 + dl * j
        lm = la + 0.5 * dl
        lb = la + dl
        a1, b1, c1, d1 = derivatives(x, v, p1, p2, mode, g, la, prm)
        a2, b2, c2, d2 = derivatives(x + hh * a1, v + hh * b1, p1 + hh * c1, p2 + hh * d1, mode, g, lm, prm)
        a3, b3, c3, d3 = derivatives(x + hh * a2, v + hh * b2, p1 + hh * c2, p2 + hh * d2, mode, g, lm, prm)
        a4, b4, c4, d4 = derivatives(x + h * a3, v + h * b3, p1 + h * c3, p2 + h * d3, mode, g, lb, prm)
        x += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        v += h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        p1 += h / 6.0 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        p2 += h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        # Stick/slip transitions (module docstring), checked once per sub-step.
        if mode == 0.0 or v * mode <= 0.0:
            v = 0.0
            fa = driving_force(x, 0.0, p1, p2, lb, prm)
            if abs(fa) > prm[PlantSlot.FS]:
                mode = 1.0 if fa > 0.0 else -1.0
            else:
                mode = 0.0
    state[PlantStateSlot.X] = x
    state[PlantStateSlot.V] = v
    state[PlantStateSlot.P1] = p1
    state[PlantStateSlot.P2] = p2
    state[PlantStateSlot.MODE] = mode


def new_state(x0: float, p1: float, p2: float) -> np.ndarray:
    """A state vector at rest (stuck) at ``x0`` with the given chamber pressures."""
    s = np.zeros(PlantStateSlot.vector_size())
    s[PlantStateSlot.X], s[PlantStateSlot.P1], s[PlantStateSlot.P2] = x0, p1, p2
    return s
