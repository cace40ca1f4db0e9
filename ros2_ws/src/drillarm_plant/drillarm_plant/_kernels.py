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

State vector (float64[5]): x, v, p_1, p_2, mode (0 stuck, +1 / -1 sliding direction).
The parameter vector layout is given by the ``P_*`` indices below (built by the axis modules).
No fastmath: results are IEEE-deterministic run to run.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# Parameter-vector layout (compile-time constants inside the kernels).
P_BETA = 0      # beta_e, Pa
P_PS = 1        # p_s, Pa
P_P0 = 2        # p_0, Pa
P_KQ = 3        # c_d w_v sqrt(2/rho), q = KQ x_v S(dp)
P_KV = 4        # k_v, m/A
P_UDZ = 5       # u_dz, A
P_DPL = 6       # dp_lam, Pa
P_A1 = 7        # A_1 (D_m), m^2 (m^3/rad)
P_A2 = 8        # A_2 (D_m)
P_V10 = 9       # V_10, m^3
P_V20 = 10      # V_20, m^3
P_G1 = 11       # dV_1/dx, m^2 (0 for the motor)
P_G2 = 12       # -dV_2/dx, m^2 (0 for the motor)
P_XL = 13       # X_L: x at which V_2 = V_20, m
P_LEAK = 14     # C, m^3/(s Pa)
P_MASS = 15     # M, kg or kg m^2
P_DAMP = 16     # B, N s/m or N m s/rad
P_FC = 17       # F_c
P_FS = 18       # F_s
P_VF = 19       # v_f
P_ALPHA = 20    # alpha_f
P_KF = 21       # k_f
P_XMIN = 22     # lower stop
P_XMAX = 23     # upper stop
P_KSTOP = 24    # stop stiffness
P_CSTOP = 25    # stop damping
N_PARAMS = 26

S_X, S_V, S_P1, S_P2, S_MODE = 0, 1, 2, 3, 4
N_STATE = 5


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
    if x > prm[P_XMAX]:
        return min(0.0, -prm[P_KSTOP] * (x - prm[P_XMAX]) - prm[P_CSTOP] * v)
    if x < prm[P_XMIN]:
        return max(0.0, prm[P_KSTOP] * (prm[P_XMIN] - x) - prm[P_CSTOP] * v)
    return 0.0


@njit(cache=True)
def driving_force(x, v, p1, p2, load, prm):
    """Net force on the moving part except friction: A_1 p_1 - A_2 p_2 - B v - F_L + F_stop."""
    return prm[P_A1] * p1 - prm[P_A2] * p2 - prm[P_DAMP] * v - load + stop_force(x, v, prm)


@njit(cache=True)
def derivatives(x, v, p1, p2, mode, g, load, prm):
    """Right-hand side (dx, dv, dp_1, dp_2) of the actuator ODE (module docstring)."""
    v1 = prm[P_V10] + prm[P_G1] * x
    v2 = prm[P_V20] + prm[P_G2] * (prm[P_XL] - x)
    q1, q2 = orifice_flows(g, p1, p2, prm[P_PS], prm[P_P0], prm[P_DPL])
    leak = prm[P_LEAK] * (p1 - p2)
    if mode == 0.0:
        v = 0.0
    dp1 = prm[P_BETA] / v1 * (q1 - prm[P_A1] * v - leak)
    dp2 = prm[P_BETA] / v2 * (-q2 + prm[P_A2] * v + leak)
    if mode == 0.0:
        return 0.0, 0.0, dp1, dp2
    ff = sliding_friction(v, mode, prm[P_FC], prm[P_FS], prm[P_VF], prm[P_ALPHA], prm[P_KF])
    return v, (driving_force(x, v, p1, p2, load, prm) - ff) / prm[P_MASS], dp1, dp2


@njit(cache=True)
def advance(state, prm, current, load0, load1, n_sub, h):
    """Integrate one control period in place: ``n_sub`` RK4 steps of ``h`` s, current held (ZOH).

    ``current`` is the clamped valve current (A); the load F_L goes linearly from ``load0``
    (start of period) to ``load1`` (end). ``state`` = [x, v, p_1, p_2, mode].
    """
    x = state[S_X]
    v = state[S_V]
    p1 = state[S_P1]
    p2 = state[S_P2]
    mode = state[S_MODE]
    g = prm[P_KQ] * valve_opening(current, prm[P_KV], prm[P_UDZ])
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
            if abs(fa) > prm[P_FS]:
                mode = 1.0 if fa > 0.0 else -1.0
            else:
                mode = 0.0
    state[S_X] = x
    state[S_V] = v
    state[S_P1] = p1
    state[S_P2] = p2
    state[S_MODE] = mode


def new_state(x0: float, p1: float, p2: float) -> np.ndarray:
    """A state vector at rest (stuck) at ``x0`` with the given chamber pressures."""
    s = np.zeros(N_STATE)
    s[S_X], s[S_P1], s[S_P2] = x0, p1, p2
    return s
