"""Numba kernels of the controller core: matrix exponential, ZOH, friction, model RHS.

Small dense linear algebra written as loops: for 3x3 .. 6x6 matrices this is far faster
than numpy calls, and it keeps one control step well under 100 us (brief, speed).
Every kernel is deterministic (no threading, fixed operation order).

The model parameter vector ``pv`` is built by :mod:`drillarm_control.model`; the index
constants below are its layout.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- layout of the model parameter vector pv (see model.py) ------------------------------
KIND = 0          # 0 slew, 1 pitch
# slew
S_A1, S_A2, S_BQ, S_PS, S_DM = 1, 2, 3, 4, 5
# pitch
P_BETA, P_A1, P_A2, P_V10, P_V20, P_L, P_M, P_BC, P_CIC, P_G, P_PS, P_P0 = range(1, 13)
# friction (both): T_f(w) on the friction shaft, w = F_N * v_output
F_C, F_S, F_VF, F_ALPHA, F_KF, F_EPS, F_N, F_INVJ, F_LEAK = range(20, 29)
PV_SIZE = 32


@njit(cache=True)
def mat_mul(a, b):
    n, m = a.shape
    p = b.shape[1]
    out = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            aik = a[i, k]
            if aik != 0.0:
                for j in range(p):
                    out[i, j] += aik * b[k, j]
    return out


@njit(cache=True)
def expm(m):
    """Matrix exponential by scaling and squaring with a degree-16 Taylor series.

    After scaling, ||M / 2^s||_inf <= 0.5, so the truncation error is below
    0.5^17 / 17! ~ 2e-20 (relative): exact to double precision for the small, well-scaled
    matrices used here (checked against scipy.linalg.expm in the tests).
    """
    n = m.shape[0]
    nrm = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += abs(m[i, j])
        nrm = max(nrm, row)
    s = 0
    while nrm > 0.5:
        nrm *= 0.5
        s += 1
    a = m * (0.5 ** s)
    e = np.eye(n)
    term = np.eye(n)
    for k in range(1, 17):
        term = mat_mul(term, a) / k
        e += term
    for _ in range(s):
        e = mat_mul(e, e)
    return e


@njit(cache=True)
def zoh(ac, bc, ts):
    """Exact zero-order-hold discretisation: [Ad Bd; 0 I] = expm([Ac Bc; 0 0] Ts)."""
    n = ac.shape[0]
    m = bc.shape[1]
    big = np.zeros((n + m, n + m))
    for i in range(n):
        for j in range(n):
            big[i, j] = ac[i, j] * ts
        for j in range(m):
            big[i, n + j] = bc[i, j] * ts
    e = expm(big)
    return e[:n, :n].copy(), e[:n, n:].copy()


# --- friction (SPEC 2.2), regularised: sgn(w) -> tanh(w / eps) ---------------------------
@njit(cache=True)
def friction_value(pv, w):
    """T_f(w) = [T_c + (T_s - T_c) exp(-(|w|/v_f)^alpha)] tanh(w/eps) + k_f w (shaft units)."""
    g = pv[F_C] + (pv[F_S] - pv[F_C]) * math.exp(-(abs(w) / pv[F_VF]) ** pv[F_ALPHA])
    return g * math.tanh(w / pv[F_EPS]) + pv[F_KF] * w


@njit(cache=True)
def friction_slope(pv, w):
    """dT_f/dw of the regularised law (bounded: T_s / eps + k_f at w = 0)."""
    aw = abs(w)
    r = aw / pv[F_VF]
    ex = math.exp(-r ** pv[F_ALPHA])
    g = pv[F_C] + (pv[F_S] - pv[F_C]) * ex
    th = math.tanh(w / pv[F_EPS])
    if aw > 0.0:
        dg = -(pv[F_S] - pv[F_C]) * ex * pv[F_ALPHA] * r ** (pv[F_ALPHA] - 1.0) / pv[F_VF]
        dg_th = dg * abs(th)       # dg/dw * tanh = (dg/d|w|) sgn(w) tanh = dg/d|w| |tanh|
    else:
        dg_th = 0.0
    return dg_th + g * (1.0 - th * th) / pv[F_EPS] + pv[F_KF]


@njit(cache=True)
def friction_accel_term(pv, v, a):
    """Friction as a known disturbance in x3' units (SPEC 3), at output velocity v, accel a.

    slew:  -(C_im/(n J_t V)) T_f(n v) - T_f'(n v) a / J_t   (F_LEAK = C_im/(n J_t V), F_N = n)
    pitch: -F_f'(v) a / m_c                                  (F_LEAK = 0, F_N = 1)
    """
    w = pv[F_N] * v
    out = -pv[F_INVJ] * friction_slope(pv, w) * a
    if pv[F_LEAK] != 0.0:
        out -= pv[F_LEAK] * friction_value(pv, w)
    return out


# --- controller-side model (SPEC 3) --------------------------------------------------------
@njit(cache=True)
def _pitch_volumes(pv, y):
    yc = min(max(y, 0.0), pv[P_L])
    return pv[P_V10] + pv[P_A1] * yc, pv[P_V20] + pv[P_A2] * (pv[P_L] - yc)


@njit(cache=True)
def model_a1(pv, y):
    """a_1 (slew, constant) or a_c1(y) (pitch), 1/s^2."""
    if pv[KIND] == 0.0:
        return pv[S_A1]
    v1, v2 = _pitch_volumes(pv, y)
    return pv[P_BETA] * (pv[P_A1] ** 2 / v1 + pv[P_A2] ** 2 / v2) / pv[P_M]


@njit(cache=True)
def model_a2(pv):
    """a_2 (slew) or a_c2 = B_c / m_c (pitch), 1/s."""
    if pv[KIND] == 0.0:
        return pv[S_A2]
    return pv[P_BC] / pv[P_M]


@njit(cache=True)
def _b_signed(pv, y, p1, p2, s):
    if pv[KIND] == 0.0:
        return pv[S_BQ] * math.sqrt(max(pv[S_PS] - s * (p1 - p2), 0.0))
    v1, v2 = _pitch_volumes(pv, y)
    if s > 0.0:
        r1 = math.sqrt(max(pv[P_PS] - p1, 0.0))
        r2 = math.sqrt(max(p2 - pv[P_P0], 0.0))
    else:
        r1 = math.sqrt(max(p1 - pv[P_P0], 0.0))
        r2 = math.sqrt(max(pv[P_PS] - p2, 0.0))
    return pv[P_BETA] * pv[P_G] * (pv[P_A1] * r1 / v1 + pv[P_A2] * r2 / v2) / pv[P_M]


@njit(cache=True)
def model_b(pv, y, p1, p2, u):
    """Input gain b (x3' per A of effective current): b_m(p_L, u) or b_c(y, p1, p2, u).

    The sign of u selects the orifice pair; at u == 0 the mean of both sides is used so
    the gain has no jump where the linearisation usually sits at standstill.
    """
    if u > 0.0:
        return _b_signed(pv, y, p1, p2, 1.0)
    if u < 0.0:
        return _b_signed(pv, y, p1, p2, -1.0)
    return 0.5 * (_b_signed(pv, y, p1, p2, 1.0) + _b_signed(pv, y, p1, p2, -1.0))


@njit(cache=True)
def model_xi(pv, y, p1, p2):
    """Known pressure term of x3': pitch leakage -beta C_ic (A1/V1 + A2/V2)(p1 - p2)/m_c; slew 0."""
    if pv[KIND] == 0.0:
        return 0.0
    v1, v2 = _pitch_volumes(pv, y)
    return -pv[P_BETA] * pv[P_CIC] * (pv[P_A1] / v1 + pv[P_A2] / v2) * (p1 - p2) / pv[P_M]


@njit(cache=True)
def stuck_disturbance(pv, p1, p2):
    """z4 of a stuck axis whose chamber pressures are held (x3' units).

    At zero speed the model's x3' vanishes exactly when the valve supplies the leakage that
    keeps the measured pressures constant. Pitch: xi already holds the measured leakage, so
    d = 0. Slew: the model folds the leakage into the load term, so with the hydraulic
    torque D_m p_L standing in for the load, d = -(C_im / (n J_t V)) D_m p_L.
    """
    if pv[KIND] == 0.0:
        return -pv[F_LEAK] * pv[S_DM] * (p1 - p2)
    return 0.0


@njit(cache=True)
def model_f3(pv, x1, x2, x3, u, p1, p2, dist, fric_state):
    """x3' = -a1 x2 - a2 x3 + b u + xi + dist (+ friction at the state if fric_state).

    ``dist`` collects z4 and any known disturbance evaluated outside (reference friction).
    """
    out = -model_a1(pv, x1) * x2 - model_a2(pv) * x3 + model_b(pv, x1, p1, p2, u) * u
    out += model_xi(pv, x1, p1, p2) + dist
    if fric_state:
        out += friction_accel_term(pv, x2, x3)
    return out


@njit(cache=True)
def rk4_step(pv, x, u, p1, p2, dist, fric_state, ts, nsub):
    """Nonlinear one-step prediction of [x1, x2, x3] over Ts with u, pressures and dist held."""
    h = ts / nsub
    x1, x2, x3 = x[0], x[1], x[2]
    for _ in range(nsub):
        k1a, k1b = x2, x3
        k1c = model_f3(pv, x1, x2, x3, u, p1, p2, dist, fric_state)
        k2a, k2b = x2 + 0.5 * h * k1b, x3 + 0.5 * h * k1c
        k2c = model_f3(pv, x1 + 0.5 * h * k1a, k2a, k2b, u, p1, p2, dist, fric_state)
        k3a, k3b = x2 + 0.5 * h * k2b, x3 + 0.5 * h * k2c
        k3c = model_f3(pv, x1 + 0.5 * h * k2a, k3a, k3b, u, p1, p2, dist, fric_state)
        k4a, k4b = x2 + h * k3b, x3 + h * k3c
        k4c = model_f3(pv, x1 + h * k3a, k4a, k4b, u, p1, p2, dist, fric_state)
        x1 += h / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a)
        x2 += h / 6.0 * (k1b + 2 * k2b + 2 * k3b + k4b)
        x3 += h / 6.0 * (k1c + 2 * k2c + 2 * k3c + k4c)
    out = np.empty(3)
    out[0], out[1], out[2] = x1, x2, x3
    return out


@njit(cache=True)
def jacobian(pv, x, u, p1, p2, dist, fric_state):
    """Jacobians of f = [x2, x3, f3] at (x, u): A (3x3), B (3,) by central differences.

    Differences are used instead of hand derivatives so the friction-at-state variant and
    the pitch volume dependence are linearised by the same code (step 1e-6 of each scale).
    """
    a = np.zeros((3, 3))
    a[0, 1] = 1.0
    a[1, 2] = 1.0
    scales = (max(abs(x[0]), 1e-2), max(abs(x[1]), 1e-3), max(abs(x[2]), 1e-1))
    for j in range(3):
        h = 1e-6 * scales[j]
        xp = x.copy()
        xm = x.copy()
        xp[j] += h
        xm[j] -= h
        fp = model_f3(pv, xp[0], xp[1], xp[2], u, p1, p2, dist, fric_state)
        fm = model_f3(pv, xm[0], xm[1], xm[2], u, p1, p2, dist, fric_state)
        a[2, j] = (fp - fm) / (2 * h)
    # d(b(u) u)/du: b is piecewise constant in sgn(u), so the derivative is b at u's side.
    b = np.zeros(3)
    b[2] = model_b(pv, x[0], p1, p2, u)
    return a, b


# --- small checks on the per-period path (one numba call instead of several numpy reductions) --
@njit(cache=True)
def reference_status(ref, n):
    """0: ref[0..n] has a non-finite value; 1: it moves; 2: all n + 1 samples equal ref[0]."""
    r0 = ref[0]
    still = True
    for i in range(n + 1):
        v = ref[i]
        if not (v == v) or v == np.inf or v == -np.inf:
            return 0
        if v != r0:
            still = False
    return 2 if still else 1


@njit(cache=True)
def all_finite(a, n):
    """True when a[0..n-1] are all finite numbers."""
    for i in range(n):
        v = a[i]
        if not (v == v) or v == np.inf or v == -np.inf:
            return False
    return True
