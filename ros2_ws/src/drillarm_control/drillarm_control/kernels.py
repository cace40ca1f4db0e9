"""Numba kernels of the controller core: matrix exponential, ZOH, friction, model RHS.

Small dense linear algebra written as loops: for 3x3 .. 6x6 matrices this is far faster
than numpy calls, and it keeps one control step well under 100 us (brief, speed).
Every kernel is deterministic (no threading, fixed operation order).

The model parameter vector ``pv`` is built by :mod:`drillarm_control.model`; its layout is
:data:`SlewModelSlot` or :data:`PitchModelSlot` (the shared slots: :data:`ModelSlot`).
"""
from __future__ import annotations

import math

import numpy as np
from drillarm_description.slots import SlotLayout
from numba import njit

# --- layout of the model parameter vector pv (built by model.build_model) -----------------
# One definition per section; each model's layout is its head, its own section and the shared
# friction section, so the kernels that serve both models (friction, the kind switch) read
# the same index in either vector.
PV_SIZE = 32
"""Length of a model parameter vector (the slots a model's layout does not name stay 0)."""
SLEW_KIND = 0.0
"""Value of the ``KIND`` slot in a slew model vector."""
PITCH_KIND = 1.0
"""Value of the ``KIND`` slot in a pitch model vector."""

_HEAD = (0, (
    ("KIND", "model kind: SLEW_KIND (0) or PITCH_KIND (1)"),
))
_SLEW = (1, (
    ("A1", "a_1 = (D_m^2 + C_im B_t) / (J_t V), 1/s^2, V = V_mt / (4 beta_e) (SPEC 3)"),
    ("A2", "a_2 = C_im / V + B_t / J_t, 1/s (SPEC 3)"),
    ("BQ", "D_m k_v c_d w_v / (sqrt(rho) n J_t V): b_m = BQ sqrt(p_s - sgn(u) p_L), "
           "rad/(s^3 A sqrt(Pa)) (SPEC 3)"),
    ("PS", "p_s, supply pressure, Pa (SPEC 1)"),
    ("DM", "D_m, motor displacement, m^3/rad (SPEC 2.3)"),
))
_PITCH = (1, (
    ("BETA", "beta_e, effective bulk modulus, Pa (SPEC 2.4)"),
    ("A1", "A_1, piston area, m^2 (SPEC 2.4)"),
    ("A2", "A_2, annulus area, m^2 (SPEC 2.4)"),
    ("V10", "V_10, chamber-1 volume at y = 0, m^3 (SPEC 2.4)"),
    ("V20", "V_20, chamber-2 volume at y = L, m^3 (SPEC 2.4)"),
    ("L", "L, stroke, m (SPEC 2.4)"),
    ("M", "m_c, moving mass, kg (SPEC 2.4)"),
    ("BC", "B_c, viscous damping, N s/m (SPEC 2.4)"),
    ("CIC", "C_ic, internal leakage coefficient, m^3/(s Pa) (SPEC 2.4)"),
    ("G", "g = c_d w_v k_v sqrt(2/rho), m^3/(s A sqrt(Pa)) (SPEC 3)"),
    ("PS", "p_s, supply pressure, Pa (SPEC 2.1)"),
    ("P0", "p_0, tank pressure, Pa (SPEC 2.1)"),
))
_FRICTION = (20, (
    ("F_C", "T_c or F_c, Coulomb friction on the friction shaft (motor shaft, piston), N m or N (SPEC 2.2)"),
    ("F_S", "T_s or F_s, static friction, N m or N (SPEC 2.2)"),
    ("F_VF", "v_f, Stribeck velocity on the friction shaft, rad/s or m/s (SPEC 2.2)"),
    ("F_ALPHA", "alpha_f, Stribeck exponent, 1 (SPEC 2.2)"),
    ("F_KF", "k_f, viscous friction, N m s/rad or N s/m (SPEC 2.2)"),
    ("F_EPS", "eps, velocity of the regularisation sgn(w) -> tanh(w / eps) on the friction shaft, "
              "rad/s or m/s (SPEC 3)"),
    ("F_N", "friction-shaft speed per output speed: n (slew), 1 (pitch)"),
    ("F_INVJ", "1 / J_t in 1/(kg m^2) (slew) or 1 / m_c in 1/kg (pitch) (SPEC 3, f_fric)"),
    ("F_LEAK", "C_im / (n J_t V) in 1/(s kg m^2) (slew), 0 (pitch) (SPEC 3, f_fric)"),
))

SlewModelSlot = SlotLayout.define("SlewModelSlot", (_HEAD, _SLEW, _FRICTION), size=PV_SIZE, module=__name__,
                                  summary="Model parameter vector ``pv`` of the slew axis (SPEC 3).")
PitchModelSlot = SlotLayout.define("PitchModelSlot", (_HEAD, _PITCH, _FRICTION), size=PV_SIZE,
                                   module=__name__,
                                   summary="Model parameter vector ``pv`` of the pitch axis (SPEC 3).")
ModelSlot = SlotLayout.define("ModelSlot", (_HEAD, _FRICTION), size=PV_SIZE, module=__name__,
                              summary="The slots every model vector has, at the same index: read by the "
                                      "kernels that serve both models.")


@njit(cache=True)
def mat_mul_into(a, b, out):
    """out = a b (out must not alias a or b). Zero entries of ``a`` are skipped, as in the product
    this replaced, so the sums are the same bit for bit."""
    n, m = a.shape
    p = b.shape[1]
    for i in range(n):
        for j in range(p):
            out[i, j] = 0.0
        for k in range(m):
            aik = a[i, k]
            if aik != 0.0:
                for j in range(p):
                    out[i, j] += aik * b[k, j]


@njit(cache=True)
def mat_mul(a, b):
    out = np.empty((a.shape[0], b.shape[1]))
    mat_mul_into(a, b, out)
    return out


@njit(cache=True)
def expm_into(m, e, work):
    """e = expm(m) by scaling and squaring with a degree-16 Taylor series; ``work``: (3, n, n) scratch.

    After scaling, ||M / 2^s||_inf <= 0.5, so the truncation error is below
    0.5^17 / 17! ~ 2e-20 (relative): exact to double precision for the small, well-scaled
    matrices used here (checked against scipy.linalg.expm in the tests). No allocation: this runs
    every MPC period (:func:`zoh`).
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
    a, term, tmp = work[0], work[1], work[2]
    f = 0.5 ** s
    for i in range(n):
        for j in range(n):
            a[i, j] = m[i, j] * f
            e[i, j] = 1.0 if i == j else 0.0
            term[i, j] = e[i, j]
    for k in range(1, 17):
        mat_mul_into(term, a, tmp)
        for i in range(n):
            for j in range(n):
                term[i, j] = tmp[i, j] / k
                e[i, j] += term[i, j]
    for _ in range(s):
        mat_mul_into(e, e, tmp)
        e[:, :] = tmp


@njit(cache=True)
def expm(m):
    """Matrix exponential (:func:`expm_into` into new arrays)."""
    n = m.shape[0]
    e = np.empty((n, n))
    expm_into(m, e, np.empty((3, n, n)))
    return e


@njit(cache=True)
def _mul_aug(ea, eb, a, b, oa, ob, plus_b):
    """[oa ob] = [ea eb; 0 I?] [a b; 0 0] blocks: oa = ea a, ob = ea b (+ eb if ``plus_b``), with the
    zero entries of ``ea`` skipped. This is :func:`mat_mul_into` of the (n + m) square matrices with
    the zero rows and the products by 0 and 1 left out; the sums keep their order, so the result is
    the same bit for bit (a sum that starts at +0.0 is not changed by adding +-0.0)."""
    mat_mul_into(ea, a, oa)
    mat_mul_into(ea, b, ob)
    if plus_b:
        n, m = eb.shape
        for i in range(n):
            for j in range(m):
                ob[i, j] += eb[i, j]


@njit(cache=True)
def zoh_into(ac, bc, ts, ad, bd, work):
    """Exact zero-order-hold discretisation: [Ad Bd; 0 I] = expm([Ac Bc; 0 0] Ts), into ``ad`` (n, n)
    and ``bd`` (n, m); ``work``: (4, >= n, >= n + m) scratch (no allocation).

    The same scaling and squaring with the degree-16 Taylor series as :func:`expm` of the augmented
    matrix, on its blocks: the powers of [A B; 0 0] are [A^k A^(k-1) B; 0 0] and the square of
    [E F; 0 I] is [E^2 E F + F; 0 I], so only the top n rows are computed (a third of the products).
    Equal to ``expm`` of the augmented matrix bit for bit (test_control_units)."""
    n = ac.shape[0]
    m = bc.shape[1]
    nrm = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += abs(ac[i, j] * ts)
        for j in range(m):
            row += abs(bc[i, j] * ts)
        nrm = max(nrm, row)
    s = 0
    while nrm > 0.5:
        nrm *= 0.5
        s += 1
    f = 0.5 ** s
    sa, sb = work[0, :n, :n], work[0, :n, n:n + m]      # the scaled matrix [Ac Bc] Ts / 2^s
    ta, tb = work[1, :n, :n], work[1, :n, n:n + m]      # the Taylor term
    pa, pb = work[2, :n, :n], work[2, :n, n:n + m]      # a product
    ea, eb = work[3, :n, :n], work[3, :n, n:n + m]      # the sum
    for i in range(n):
        for j in range(n):
            sa[i, j] = (ac[i, j] * ts) * f
        for j in range(m):
            sb[i, j] = (bc[i, j] * ts) * f
    # k = 1: the product I [A B; 0 0] (0.0 + 1.0 x, as mat_mul_into sums it), then / 1
    for i in range(n):
        for j in range(n):
            ta[i, j] = (0.0 + 1.0 * sa[i, j]) / 1
            ea[i, j] = (1.0 if i == j else 0.0) + ta[i, j]
        for j in range(m):
            tb[i, j] = (0.0 + 1.0 * sb[i, j]) / 1
            eb[i, j] = 0.0 + tb[i, j]
    for k in range(2, 17):
        _mul_aug(ta, tb, sa, sb, pa, pb, False)
        for i in range(n):
            for j in range(n):
                ta[i, j] = pa[i, j] / k
                ea[i, j] += ta[i, j]
            for j in range(m):
                tb[i, j] = pb[i, j] / k
                eb[i, j] += tb[i, j]
    for _ in range(s):
        _mul_aug(ea, eb, ea, eb, pa, pb, True)
        for i in range(n):
            for j in range(n):
                ea[i, j] = pa[i, j]
            for j in range(m):
                eb[i, j] = pb[i, j]
    for i in range(n):
        for j in range(n):
            ad[i, j] = ea[i, j]
        for j in range(m):
            bd[i, j] = eb[i, j]


@njit(cache=True)
def zoh(ac, bc, ts):
    """:func:`zoh_into` into new arrays: (Ad, Bd)."""
    n, m = ac.shape[0], bc.shape[1]
    ad, bd = np.empty((n, n)), np.empty((n, m))
    zoh_into(ac, bc, ts, ad, bd, np.empty((4, n, n + m)))
    return ad, bd


# --- friction (SPEC 2.2), regularised: sgn(w) -> tanh(w / eps) ---------------------------
@njit(cache=True)
def friction_value(pv, w):
    """T_f(w) = [T_c + (T_s - T_c) exp(-(|w|/v_f)^alpha)] tanh(w/eps) + k_f w (shaft units)."""
    g = pv[ModelSlot.F_C] + (pv[ModelSlot.F_S] - pv[ModelSlot.F_C]) * math.exp(
        -(abs(w) / pv[ModelSlot.F_VF]) ** pv[ModelSlot.F_ALPHA])
    return g * math.tanh(w / pv[ModelSlot.F_EPS]) + pv[ModelSlot.F_KF] * w


@njit(cache=True)
def friction_slope(pv, w):
    """dT_f/dw of the regularised law (bounded: T_s / eps + k_f at w = 0)."""
    aw = abs(w)
    r = aw / pv[ModelSlot.F_VF]
    ex = math.exp(-r ** pv[ModelSlot.F_ALPHA])
    g = pv[ModelSlot.F_C] + (pv[ModelSlot.F_S] - pv[ModelSlot.F_C]) * ex
    th = math.tanh(w / pv[ModelSlot.F_EPS])
    if aw > 0.0:
        dg = (-(pv[ModelSlot.F_S] - pv[ModelSlot.F_C]) * ex * pv[ModelSlot.F_ALPHA]
              * r ** (pv[ModelSlot.F_ALPHA] - 1.0) / pv[ModelSlot.F_VF])
        dg_th = dg * abs(th)       # dg/dw * tanh = (dg/d|w|) sgn(w) tanh = dg/d|w| |tanh|
    else:
        dg_th = 0.0
    return dg_th + g * (1.0 - th * th) / pv[ModelSlot.F_EPS] + pv[ModelSlot.F_KF]


@njit(cache=True)
def friction_accel_term(pv, v, a):
    """Friction as a known disturbance in x3' units (SPEC 3), at output velocity v, accel a.

    slew:  -(C_im/(n J_t V)) T_f(n v) - T_f'(n v) a / J_t   (F_LEAK = C_im/(n J_t V), F_N = n)
    pitch: -F_f'(v) a / m_c                                  (F_LEAK = 0, F_N = 1)
    """
    w = pv[ModelSlot.F_N] * v
    out = -pv[ModelSlot.F_INVJ] * friction_slope(pv, w) * a
    if pv[ModelSlot.F_LEAK] != 0.0:
        out -= pv[ModelSlot.F_LEAK] * friction_value(pv, w)
    return out


# --- controller-side model (SPEC 3) --------------------------------------------------------
@njit(cache=True)
def _pitch_volumes(pv, y):
    yc = min(max(y, 0.0), pv[PitchModelSlot.L])
    return (pv[PitchModelSlot.V10] + pv[PitchModelSlot.A1] * yc,
            pv[PitchModelSlot.V20] + pv[PitchModelSlot.A2] * (pv[PitchModelSlot.L] - yc))


@njit(cache=True)
def model_a1(pv, y):
    """a_1 (slew, constant) or a_c1(y) (pitch), 1/s^2."""
    if pv[ModelSlot.KIND] == SLEW_KIND:
        return pv[SlewModelSlot.A1]
    v1, v2 = _pitch_volumes(pv, y)
    return (pv[PitchModelSlot.BETA] * (pv[PitchModelSlot.A1] ** 2 / v1 + pv[PitchModelSlot.A2] ** 2 / v2)
            / pv[PitchModelSlot.M])


@njit(cache=True)
def model_a2(pv):
    """a_2 (slew) or a_c2 = B_c / m_c (pitch), 1/s."""
    if pv[ModelSlot.KIND] == SLEW_KIND:
        return pv[SlewModelSlot.A2]
    return pv[PitchModelSlot.BC] / pv[PitchModelSlot.M]


@njit(cache=True)
def _b_signed(pv, y, p1, p2, s):
    if pv[ModelSlot.KIND] == SLEW_KIND:
        return pv[SlewModelSlot.BQ] * math.sqrt(max(pv[SlewModelSlot.PS] - s * (p1 - p2), 0.0))
    v1, v2 = _pitch_volumes(pv, y)
    if s > 0.0:
        r1 = math.sqrt(max(pv[PitchModelSlot.PS] - p1, 0.0))
        r2 = math.sqrt(max(p2 - pv[PitchModelSlot.P0], 0.0))
    else:
        r1 = math.sqrt(max(p1 - pv[PitchModelSlot.P0], 0.0))
        r2 = math.sqrt(max(pv[PitchModelSlot.PS] - p2, 0.0))
    return (pv[PitchModelSlot.BETA] * pv[PitchModelSlot.G]
            * (pv[PitchModelSlot.A1] * r1 / v1 + pv[PitchModelSlot.A2] * r2 / v2) / pv[PitchModelSlot.M])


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
    if pv[ModelSlot.KIND] == SLEW_KIND:
        return 0.0
    v1, v2 = _pitch_volumes(pv, y)
    return (-pv[PitchModelSlot.BETA] * pv[PitchModelSlot.CIC]
            * (pv[PitchModelSlot.A1] / v1 + pv[PitchModelSlot.A2] / v2) * (p1 - p2) / pv[PitchModelSlot.M])


@njit(cache=True)
def stuck_disturbance(pv, p1, p2):
    """z4 of a stuck axis whose chamber pressures are held (x3' units).

    At zero speed the model's x3' vanishes exactly when the valve supplies the leakage that
    keeps the measured pressures constant. Pitch: xi already holds the measured leakage, so
    d = 0. Slew: the model folds the leakage into the load term, so with the hydraulic
    torque D_m p_L standing in for the load, d = -(C_im / (n J_t V)) D_m p_L.
    """
    if pv[ModelSlot.KIND] == SLEW_KIND:
        return -pv[ModelSlot.F_LEAK] * pv[SlewModelSlot.DM] * (p1 - p2)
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
def rk4_step_into(pv, x, u, p1, p2, dist, fric_state, ts, nsub, out):
    """Nonlinear one-step prediction of [x1, x2, x3] over Ts with u, pressures and dist held, into
    ``out`` (3,)."""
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
    out[0], out[1], out[2] = x1, x2, x3


@njit(cache=True)
def rk4_step(pv, x, u, p1, p2, dist, fric_state, ts, nsub):
    """:func:`rk4_step_into` into a new array."""
    out = np.empty(3)
    rk4_step_into(pv, x, u, p1, p2, dist, fric_state, ts, nsub, out)
    return out


@njit(cache=True)
def jacobian_into(pv, x, u, p1, p2, dist, fric_state, a, b):
    """Jacobians of f = [x2, x3, f3] at (x, u) into ``a`` (3x3) and ``b`` (3,), by central differences.

    Differences are used instead of hand derivatives so the friction-at-state variant and
    the pitch volume dependence are linearised by the same code (step 1e-6 of each scale).
    """
    for i in range(3):
        for j in range(3):
            a[i, j] = 0.0
        b[i] = 0.0
    a[0, 1] = 1.0
    a[1, 2] = 1.0
    x0, x1, x2 = x[0], x[1], x[2]
    scales = (max(abs(x0), 1e-2), max(abs(x1), 1e-3), max(abs(x2), 1e-1))
    for j in range(3):
        h = 1e-6 * scales[j]
        fp = model_f3(pv, x0 + h if j == 0 else x0, x1 + h if j == 1 else x1, x2 + h if j == 2 else x2,
                      u, p1, p2, dist, fric_state)
        fm = model_f3(pv, x0 - h if j == 0 else x0, x1 - h if j == 1 else x1, x2 - h if j == 2 else x2,
                      u, p1, p2, dist, fric_state)
        a[2, j] = (fp - fm) / (2 * h)
    # d(b(u) u)/du: b is piecewise constant in sgn(u), so the derivative is b at u's side.
    b[2] = model_b(pv, x0, p1, p2, u)


@njit(cache=True)
def jacobian(pv, x, u, p1, p2, dist, fric_state):
    """:func:`jacobian_into` into new arrays: (A, B)."""
    a = np.empty((3, 3))
    b = np.empty(3)
    jacobian_into(pv, x, u, p1, p2, dist, fric_state, a, b)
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
