"""LTV-MPC with the dense QP solver DAQP (default) or OSQP (SPEC 4.2; paper 3.1).

Every period, at the ESO state x0 = [z1, z2, z3] and the last input u(k-1):

1. linearise x' = f(x, u) (SPEC 3 model incl. z4, known terms and - in the paper's
   friction mode - friction at the state): Jacobians A, B (central differences);
2. discretise exactly (ZOH via the matrix exponential of [A B e3; 0 0 0] Ts, numba);
3. residual d_e = x^(k+1) - Ad x0 - Bd u(k-1) from a nonlinear one-step prediction (RK4,
   ``nsub`` sub-steps) that includes friction and z4; over the horizon the disturbance
   sequence is d_e + Gd (w_i - w_0) with w_i the reference friction feedforward at
   t_k + i Ts (the paper's Pi_t M_t term);
4. augmented delta-u form xi = [x; u(k-1)], decision dU = [du_0 .. du_{Nc-1}] (u held
   after Nc), condensed prediction Y = E xi + T dU + Pi M;
5. cost J = sum_{i=1..Np} Q (y_i - r_i)^2 + sum_{i<Nc} R du_i^2 + sum_{i<Nc} S u_i^2
   + rho eps^2, with y in rad or m and u, du in **mA** (the paper's scale, SPEC 4.2);
6. constraints |u_i| <= u_lim, |du_i| <= du_max, y_min - eps <= y_i <= y_max + eps, eps >= 0.

The QP is filled in OSQP's sparse form (fixed pattern: :class:`QPLayout`, one definition of the
variables, rows, CSC order and workspace that the pattern and :func:`build_qp` share); the solver backend
(:mod:`drillarm_control.qp_backends`, setting ``mpc.solver``) takes it in its own form:
DAQP as dense H, f, A with the du and slack bounds as simple bounds, set up once and
hot-started from the previous working set; OSQP set up once with only the numeric values
updated, warm-started from the shifted previous plan, with a fixed adaptive-rho interval.
Neither has a time limit, so the result is a deterministic function of the inputs.

A solve that the backend does not certify (or that returns non-finite numbers) is never applied:
the controller uses the next move of the previous plan (shifted), or holds u(k-1) when no
plan is left, and counts the fallback.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from drillarm_description.slots import SlotLayout
from drillarm_msgs_py import schema
from drillarm_msgs_py.schema import setting
from numba import njit

from . import kernels as K
from .model import AxisModel
from .qp_backends import (
    DAQP_OUT_SIZE,
    SOLVERS,
    DaqpBackend,
    daqp_solve_dense,
    make_backend,
)

_INF = 1e30
_SLACK_SCALE = 1e-3   # eps = _SLACK_SCALE * s: slack variable s in mrad / mm (QP conditioning)


WEIGHT_MAX = 1e20
"""Upper end of the MPC weight ranges (the tuner searches Q up to 2e17 on the pitch axis in m)."""
HORIZON_MAX = 100
"""Longest prediction / control horizon, samples (the tuner searches Np 5..20; the QP grows as Np Nc)."""


@dataclass(frozen=True)
class MPCParams:
    """LTV-MPC tuning (SPEC 4.2). Weights: y in rad or m, u and du in mA.

    One declaration per field (drillarm_msgs_py.schema.setting): description, unit and range give the
    ROS parameter ``<axis>.mpc.<field>`` and :meth:`validate`. ``u_max``, ``y_min``, ``y_max`` come
    from the plant model (configs._DERIVED), not from a configuration or a parameter.
    """

    Np: int = setting(10, "Prediction horizon Np (SPEC 4.2, 4.3); Nc <= Np", unit="samples",
                      range=(1, HORIZON_MAX), read_only=False)
    Nc: int = setting(3, "Control horizon Nc: moves optimised, u held after them (SPEC 4.2); 1 <= Nc <= Np",
                      unit="samples", range=(1, HORIZON_MAX), read_only=False)
    Q: float = setting(2e12, "Output weight Q on (y - r)^2, y in rad (slew) or m (pitch) (SPEC 4.2)",
                       unit="1/rad^2 or 1/m^2", range=(0.0, WEIGHT_MAX), open_low=True, read_only=False)
    R: float = setting(8e4, "Increment weight R on du^2, du in mA (SPEC 4.2); R and S not both 0",
                       unit="1/mA^2", range=(0.0, WEIGHT_MAX), read_only=False)
    S: float = setting(1100.0, "Input weight S on u^2, u in mA (SPEC 4.2); R and S not both 0",
                       unit="1/mA^2", range=(0.0, WEIGHT_MAX), read_only=False)
    rho: float = setting(1e15, "Slack weight rho of the softened output limits "
                         "y_min - eps <= y <= y_max + eps "
                         "(SPEC 4.2)", unit="1/rad^2 or 1/m^2", range=(0.0, WEIGHT_MAX), open_low=True,
                         read_only=False)
    u_max: float = setting(0.019, "Limit on the effective current: valve limit minus the dead-zone offset "
                           "(from the plant model, SPEC 4.2)", unit="A", range=(0.0, 1.0), open_low=True)
    du_max: float = setting(0.005, "Increment limit |du| per control period (SPEC 4.2: 5 mA)", unit="A",
                            range=(0.0, 1.0), open_low=True, read_only=False)
    y_min: float = setting(0.0, "Lower output limit (from the plant model, SPEC 4.2)", unit="rad or m")
    y_max: float = setting(2.0, "Upper output limit (from the plant model, SPEC 4.2)", unit="rad or m")
    nsub: int = setting(4, "RK4 sub-steps of the nonlinear one-step prediction of the residual d_e "
                        "(SPEC 4.2)",
                        unit="steps", range=(1, 100), read_only=False)
    eps_abs: float = setting(1e-7, "Absolute tolerance of the OSQP solver (qp_backends.py; SPEC 4.2)",
                             unit="QP units", range=(0.0, 1.0), open_low=True, read_only=False)
    eps_rel: float = setting(1e-7, "Relative tolerance of the OSQP solver (qp_backends.py; SPEC 4.2)",
                             unit="1", range=(0.0, 1.0), open_low=True, read_only=False)
    max_iter: int = setting(1000, "Iteration limit of the QP solver; reaching it counts as a failed solve "
                            "(the previous plan is used, SPEC 4.2)", unit="iterations", range=(1, 1_000_000),
                            read_only=False)
    solver: str = setting(SOLVERS[0], "QP solver backend: daqp (dense dual active set, the default) or "
                          "osqp (ADMM), qp_backends.py (SPEC 4.2)", choices=SOLVERS,
                          read_only=False)

    def validate(self, prefix: str = "mpc") -> MPCParams:
        """Each field against its schema (type, finite, range, choices), then the relations between
        fields; ValueError starting with ``prefix``."""
        def bad(msg: str) -> None:
            raise ValueError(f"{prefix}: {msg}")

        try:
            schema.validate(self)
        except ValueError as exc:
            bad(str(exc))
        if self.Nc > self.Np:
            bad(f"Nc must be <= Np (control horizon inside the prediction horizon), got Nc={self.Nc}, "
                f"Np={self.Np}")
        if self.R <= 0 and self.S <= 0:
            bad("R and S cannot both be 0 (the QP would be unbounded in the control moves)")
        if not self.y_min < self.y_max:
            bad(f"need y_min < y_max, got {self.y_min!r}, {self.y_max!r}")
        return self


# --- QP layout (SPEC 4.2) --------------------------------------------------------------------
# One definition of the variables, the constraint rows, the CSC order of P and A and the
# workspace: _qp_dims, _work_offsets, _fill_p and _fill_a. QPLayout (Python: the solver's
# pattern, the views of the workspace) and build_qp (numba: the numbers every period) both
# call them, so the pattern and the values cannot go out of step.

@njit(cache=True)
def _qp_dims(np_, nc):
    """(n, m, n_px, n_ax, r_du, r_u, r_yhi, r_ylo, r_slack) of the QP with horizons Np, Nc.

    Variables: du_0 .. du_{Nc-1} (mA) at 0 .. Nc-1, the slack s (mrad or mm) at Nc; n = Nc + 1.
    Rows of A, m in all: [r_du, r_du + Nc) |du_j| <= du_max; [r_u, r_u + Nc) |u_j| <= u_max;
    [r_yhi, r_yhi + Np) y_{i+1} <= y_max + eps; [r_ylo, r_ylo + Np) y_{i+1} >= y_min - eps;
    r_slack: s >= 0. n_px, n_ax: nonzeros of P (upper triangle) and of A.
    """
    n = nc + 1
    r_du = 0
    r_u = r_du + nc
    r_yhi = r_u + nc
    r_ylo = r_yhi + np_
    r_slack = r_ylo + np_
    m = r_slack + 1
    n_px = nc * (nc + 1) // 2 + 1
    n_ax = 0
    for j in range(nc):
        n_ax += 1 + (nc - j) + 2 * (np_ - j)
    n_ax += 2 * np_ + 1
    return n, m, n_px, n_ax, r_du, r_u, r_yhi, r_ylo, r_slack


@njit(cache=True)
def _work_offsets(np_, nc):
    """Starts of the workspace segments px, q, ax, l, u, yfree, srsp, then the workspace size.

    px, q, ax, l, u: the QP in OSQP's form (u right after l: :func:`check_qp`); yfree: free output
    response (u held at u(k-1)), rad or m; srsp: output step response per mA, rad/mA or m/mA
    (both over Np samples).
    """
    n, m, n_px, n_ax, _, _, _, _, _ = _qp_dims(np_, nc)
    o_px = 0
    o_q = o_px + n_px
    o_ax = o_q + n
    o_l = o_ax + n_ax
    o_u = o_l + m
    o_yfree = o_u + m
    o_srsp = o_yfree + np_
    size = o_srsp + np_
    return o_px, o_q, o_ax, o_l, o_u, o_yfree, o_srsp, size


LIN_SCRATCH = 51 + 60
"""Length of the workspace's scratch tail after ``size`` (:func:`build_qp`'s linearisation: A_c, B_c,
[B_c G], A_d, [B_d G_d] and six 3-vectors, then the ZOH's 4 x 3 x 5 work); not part of the QP."""


@njit(cache=True)
def _fill_p(np_, nc, srsp, q_w, r_w, s_w, rho, px, p_rows, p_ptr, with_pattern):
    """Upper triangle of P in CSC order: values into ``px``; if ``with_pattern``, the pattern into
    ``p_rows``/``p_ptr`` too (once, for :class:`QPLayout`; build_qp passes empty arrays).

    dU block (dense, T[i, j] = srsp[i - j]): Q T'T + R I + S (sum of the u_i over i < Nc); slack
    diagonal rho eps^2 with eps = _SLACK_SCALE s. Returns the number of nonzeros.
    """
    k = 0
    for col in range(nc):
        if with_pattern:
            p_ptr[col] = k
        for row in range(col + 1):
            acc = 0.0
            for i in range(col, np_):
                acc += srsp[i - row] * srsp[i - col]
            px[k] = q_w * acc + s_w * (nc - col) + (r_w if row == col else 0.0)
            if with_pattern:
                p_rows[k] = row
            k += 1
    px[k] = rho * _SLACK_SCALE * _SLACK_SCALE
    if with_pattern:
        p_ptr[nc] = k
        p_rows[k] = nc
        p_ptr[nc + 1] = k + 1
    return k + 1


@njit(cache=True)
def _fill_a(np_, nc, srsp, ax, a_rows, a_ptr, with_pattern):
    """A in CSC order (rows: :func:`_qp_dims`): values into ``ax``; if ``with_pattern``, the pattern
    into ``a_rows``/``a_ptr`` too (as :func:`_fill_p`).

    Column du_j: 1 in its du row, 1 in the u rows j .. Nc-1 (u_m = u(k-1) + sum_{j <= m} du_j),
    srsp[i - j] in the y upper and y lower rows i >= j. Column s: -_SLACK_SCALE in the y upper
    rows, +_SLACK_SCALE in the y lower rows, 1 in the slack row. Returns the number of nonzeros.
    """
    _, _, _, _, r_du, r_u, r_yhi, r_ylo, r_slack = _qp_dims(np_, nc)
    k = 0
    for j in range(nc):
        if with_pattern:
            a_ptr[j] = k
        ax[k] = 1.0                  # du bound
        if with_pattern:
            a_rows[k] = r_du + j
        k += 1
        for mm in range(j, nc):      # u bounds
            ax[k] = 1.0
            if with_pattern:
                a_rows[k] = r_u + mm
            k += 1
        for i in range(j, np_):      # y upper
            ax[k] = srsp[i - j]
            if with_pattern:
                a_rows[k] = r_yhi + i
            k += 1
        for i in range(j, np_):      # y lower
            ax[k] = srsp[i - j]
            if with_pattern:
                a_rows[k] = r_ylo + i
            k += 1
    if with_pattern:
        a_ptr[nc] = k
    for i in range(np_):
        ax[k] = -_SLACK_SCALE
        if with_pattern:
            a_rows[k] = r_yhi + i
        k += 1
    for i in range(np_):
        ax[k] = _SLACK_SCALE
        if with_pattern:
            a_rows[k] = r_ylo + i
        k += 1
    ax[k] = 1.0
    if with_pattern:
        a_rows[k] = r_slack
        a_ptr[nc + 1] = k + 1
    return k + 1


class QPLayout:
    """The QP of horizons ``Np``, ``Nc`` (SPEC 4.2): sizes, row blocks, CSC pattern, workspace views.

    Rows (``rows``, slices of A's rows, in this order): 'du', 'u', 'y_upper', 'y_lower', 'slack'.
    Workspace (``work``, slices of the float64 array that :func:`build_qp` fills): 'px', 'q',
    'ax', 'l', 'u' (the QP in OSQP's form), 'yfree', 'srsp'; ``size`` its length.
    """

    def __init__(self, Np: int, Nc: int):
        self.Np, self.Nc = int(Np), int(Nc)
        n, m, n_px, n_ax, r_du, r_u, r_yhi, r_ylo, r_slack = _qp_dims(self.Np, self.Nc)
        self.n, self.m, self.n_px, self.n_ax = n, m, n_px, n_ax
        self.rows = {"du": slice(r_du, r_du + self.Nc), "u": slice(r_u, r_u + self.Nc),
                     "y_upper": slice(r_yhi, r_yhi + self.Np), "y_lower": slice(r_ylo, r_ylo + self.Np),
                     "slack": slice(r_slack, r_slack + 1)}
        off = _work_offsets(self.Np, self.Nc)
        names = ("px", "q", "ax", "l", "u", "yfree", "srsp")
        self.work = {k: slice(off[i], off[i + 1]) for i, k in enumerate(names)}
        self.size = off[7]
        self.p_rows = np.zeros(n_px, dtype=np.int64)
        self.p_ptr = np.zeros(n + 1, dtype=np.int64)
        self.a_rows = np.zeros(n_ax, dtype=np.int64)
        self.a_ptr = np.zeros(n + 1, dtype=np.int64)
        # the same fill code as build_qp, run once in Python (bounds-checked) to record the pattern
        srsp = np.zeros(self.Np)
        kp = _fill_p.py_func(self.Np, self.Nc, srsp, 0.0, 0.0, 0.0, 0.0, np.zeros(n_px), self.p_rows,
                             self.p_ptr, True)
        ka = _fill_a.py_func(self.Np, self.Nc, srsp, np.zeros(n_ax), self.a_rows, self.a_ptr, True)
        if (kp, ka) != (n_px, n_ax):     # _qp_dims counts what _fill_p / _fill_a write
            raise AssertionError(f"QP layout: {kp}, {ka} nonzeros written, {n_px}, {n_ax} counted")

    @property
    def pattern(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p_rows, p_ptr, a_rows, a_ptr): CSC patterns of P (upper triangle) and A."""
        return self.p_rows, self.p_ptr, self.a_rows, self.a_ptr


QPSettingSlot = SlotLayout.define("QPSettingSlot", [(0, (
    ("NP", "N_p, prediction horizon, samples"),
    ("NC", "N_c, control horizon, samples"),
    ("Q", "output weight, 1/rad^2 or 1/m^2"),
    ("R", "increment weight, 1/mA^2"),
    ("S", "input weight, 1/mA^2"),
    ("RHO", "slack weight, 1/rad^2 or 1/m^2"),
    ("ULIM", "u_max, effective current limit, mA"),
    ("DULIM", "du_max, increment limit per period, mA"),
    ("YMIN", "lower output limit, rad or m"),
    ("YMAX", "upper output limit, rad or m"),
    ("FRIC", "1: friction at the state in the linearisation and the prediction (paper's mode), 0: not"),
    ("TS", "T_s, control period, s"),
    ("NSUB", "RK4 sub-steps of the nonlinear one-step prediction"),
))], module=__name__, summary="Settings vector ``cfg`` of :func:`build_qp` (SPEC 4.2; one array, few numba "
                              "arguments).")


@njit(cache=True)
def build_qp(pv, cfg, x0, z4, u_prev, p1, p2, w_seq, ref, work):
    """Fill the QP vectors (OSQP form: Px, q, Ax, l, u) of one period into ``work``.

    Layout of ``work``: :func:`_work_offsets` (views: :class:`QPLayout`); settings in ``cfg``
    (:data:`QPSettingSlot`); CSC order of the values: :func:`_fill_p`, :func:`_fill_a`. Returns False if
    any number is non-finite or a bound pair is crossed (:func:`check_qp`; the QP is then not
    sent to the solver and the controller falls back). Units: u_prev in A; decision variables du
    in mA and the slack in mrad/mm.
    """
    np_ = int(cfg[QPSettingSlot.NP])
    nc = int(cfg[QPSettingSlot.NC])
    q_w, r_w = cfg[QPSettingSlot.Q], cfg[QPSettingSlot.R]
    s_w, rho = cfg[QPSettingSlot.S], cfg[QPSettingSlot.RHO]
    u_lim_ma, du_lim_ma = cfg[QPSettingSlot.ULIM], cfg[QPSettingSlot.DULIM]
    y_min, y_max = cfg[QPSettingSlot.YMIN], cfg[QPSettingSlot.YMAX]
    fric_state = cfg[QPSettingSlot.FRIC] != 0.0
    ts = cfg[QPSettingSlot.TS]
    nsub = int(cfg[QPSettingSlot.NSUB])
    n, m_rows, n_px, n_ax, r_du, r_u, r_yhi, r_ylo, r_slack = _qp_dims(np_, nc)
    o_px, o_q, o_ax, o_l, o_u, o_yfree, o_srsp, size = _work_offsets(np_, nc)
    px = work[o_px:o_px + n_px]
    qv = work[o_q:o_q + n]
    ax = work[o_ax:o_ax + n_ax]
    lv = work[o_l:o_l + m_rows]
    uv = work[o_u:o_u + m_rows]
    yfree = work[o_yfree:o_yfree + np_]
    srsp = work[o_srsp:o_srsp + np_]

    # the linearisation's small arrays live in the workspace's scratch tail (no allocation per period)
    scr = work[size:size + LIN_SCRATCH]
    ac = scr[0:9].reshape((3, 3))
    bc = scr[9:12]
    bg = scr[12:18].reshape((3, 2))
    ad = scr[18:27].reshape((3, 3))
    bgd = scr[27:33].reshape((3, 2))
    xn, de, x, xt, h, accv = scr[33:36], scr[36:39], scr[39:42], scr[42:45], scr[45:48], scr[48:51]
    zw = scr[51:LIN_SCRATCH].reshape((4, 3, 5))
    dist0 = z4 + w_seq[0]
    K.jacobian_into(pv, x0, u_prev, p1, p2, dist0, fric_state, ac, bc)
    for i in range(3):
        bg[i, 0] = bc[i]
        bg[i, 1] = 0.0
    bg[2, 1] = 1.0
    K.zoh_into(ac, bg, ts, ad, bgd, zw)
    K.rk4_step_into(pv, x0, u_prev, p1, p2, dist0, fric_state, ts, nsub, xn)
    for i in range(3):
        acc = xn[i] - bgd[i, 0] * u_prev
        for j in range(3):
            acc -= ad[i, j] * x0[j]
        de[i] = acc
    # free response (u held at u_prev) and step response per mA
    for i in range(3):
        x[i] = x0[i]
    for i in range(np_):
        wi = w_seq[i] - w_seq[0]
        for r in range(3):
            acc = bgd[r, 0] * u_prev + de[r] + bgd[r, 1] * wi
            for c in range(3):
                acc += ad[r, c] * x[c]
            xt[r] = acc
        x[:] = xt
        yfree[i] = x[0]
    for i in range(3):
        h[i] = bgd[i, 0] * 1e-3
        accv[i] = 0.0
    for m in range(np_):
        accv += h
        srsp[m] = accv[0]            # position response m+1 samples after a unit (1 mA) step
        for r in range(3):
            acc = 0.0
            for c in range(3):
                acc += ad[r, c] * h[c]
            xt[r] = acc
        h[:] = xt
    # T[i, j] = srsp[i - j] for i >= j (y_{i+1} response to du_j)
    u_prev_ma = u_prev * 1e3
    no_pattern = np.empty(0, dtype=np.int64)
    _fill_p(np_, nc, srsp, q_w, r_w, s_w, rho, px, no_pattern, no_pattern, False)
    for j in range(nc):
        acc = 0.0
        for i in range(j, np_):
            acc += srsp[i - j] * (yfree[i] - ref[i + 1])
        qv[j] = q_w * acc + s_w * u_prev_ma * (nc - j)
    qv[nc] = 0.0
    _fill_a(np_, nc, srsp, ax, no_pattern, no_pattern, False)
    for j in range(nc):
        lv[r_du + j] = -du_lim_ma
        uv[r_du + j] = du_lim_ma
        lv[r_u + j] = -u_lim_ma - u_prev_ma
        uv[r_u + j] = u_lim_ma - u_prev_ma
    for i in range(np_):
        lv[r_yhi + i] = -_INF
        uv[r_yhi + i] = y_max - yfree[i]
        lv[r_ylo + i] = y_min - yfree[i]
        uv[r_ylo + i] = _INF
    lv[r_slack] = 0.0
    uv[r_slack] = _INF
    return check_qp(work, size, o_l, m_rows)


@njit(cache=True)
def check_qp(work, n_fin, l_off, m_rows):
    """True when work[0..n_fin) are finite and every bound pair l <= u is sound (l at l_off, u after)."""
    for i in range(n_fin):
        v = work[i]
        if not (v == v) or v == np.inf or v == -np.inf:
            return False
    for i in range(m_rows):
        lo, hi = work[l_off + i], work[l_off + m_rows + i]
        # solvers refuse l > u, and |bounds| beyond their infinity (1e30) would be clipped into a crossing
        if not (lo <= hi) or lo > _INF or hi < -_INF:
            return False
    return True


PLAN_LEFT, PLAN_FALLBACKS, PLAN_SOLVES = 0, 1, 2
"""Slots of the MPC's integer state ``ist``: moves of the accepted plan not yet used, QP failures,
QPs built."""
FALLBACK_NONE, FALLBACK_SHIFTED, FALLBACK_HOLD = 0, 1, 2
FALLBACKS: tuple[str | None, ...] = (None, "shifted_plan", "hold")
"""``last_info['fallback']`` by fallback code."""
OUT_FALLBACK, OUT_PREDICTED_Y1, OUT_INPUTS_OK, OUT_SOLVED = DAQP_OUT_SIZE, DAQP_OUT_SIZE + 1, \
    DAQP_OUT_SIZE + 2, DAQP_OUT_SIZE + 3
OUT_SIZE = DAQP_OUT_SIZE + 4
"""Slots of the ``out`` vector of :func:`mpc_period`: the backend's (qp_backends.DAQP_OUT_*), then the
fallback code, the predicted y_1, whether the QP was sound and whether its solution was applied."""


@njit(cache=True)
def apply_plan(plan, ist, solved, x, u_prev, du_max, u_max, work, o_yfree, o_srsp, out):
    """The increment of this period from the solve's outcome (SPEC 4.2, fallback), in A; sets ``ist``.

    A certified solution x (mA) becomes the plan; after a failed solve the accepted plan is shifted
    by one move (while it lasts), then du = 0. du and u_prev + du are clamped to the limits.
    """
    nc = plan.size
    ist[PLAN_SOLVES] += 1
    if solved:
        for i in range(nc):
            plan[i] = x[i]
        for i in range(nc):
            plan[i] *= 1e-3
        ist[PLAN_LEFT] = nc
        du = plan[0]
        fb = FALLBACK_NONE
    else:
        ist[PLAN_FALLBACKS] += 1
        if ist[PLAN_LEFT] > 1:
            for i in range(nc - 1):
                plan[i] = plan[i + 1]
            plan[nc - 1] = 0.0
            ist[PLAN_LEFT] -= 1
            du = plan[0]
            fb = FALLBACK_SHIFTED
        else:
            for i in range(nc):
                plan[i] = 0.0
            ist[PLAN_LEFT] = 0
            du = 0.0
            fb = FALLBACK_HOLD
    du = min(max(du, -du_max), du_max)
    u_new = min(max(u_prev + du, -u_max), u_max)
    out[OUT_FALLBACK] = fb
    out[OUT_PREDICTED_Y1] = work[o_yfree] + work[o_srsp] * du * 1e3
    return u_new - u_prev


@njit(cache=True)
def mpc_period(pv, cfg, x0, z4, u_prev, p1, p2, w_seq, ref, work, n_fin, l_off, m_rows, o_px, o_q, o_ax,
               o_yfree, o_srsp, p_rows, p_ptr, a_rows, a_ptr, h, ag, f, bu, bl, sense, xs, x, addrs,
               res_i32, res_f64, plan, ist, du_max, u_max, out):
    """One MPC period with the DAQP backend in one compiled call: :func:`build_qp`, the solve
    (:func:`qp_backends.daqp_solve_dense`) and :func:`apply_plan`. Returns du (A)."""
    ok_inputs = build_qp(pv, cfg, x0, z4, u_prev, p1, p2, w_seq, ref, work)
    n_px = p_rows.size
    n_ax = a_rows.size
    n = xs.size
    solved = False
    out[OUT_INPUTS_OK] = 1.0 if ok_inputs else 0.0
    if ok_inputs:
        solved = daqp_solve_dense(p_rows, p_ptr, a_rows, a_ptr, work[o_px:o_px + n_px], work[o_q:o_q + n],
                                  work[o_ax:o_ax + n_ax], work[l_off:l_off + m_rows],
                                  work[l_off + m_rows:l_off + 2 * m_rows], h, ag, f, bu, bl, sense, xs, x,
                                  addrs, res_i32, res_f64, out)
    out[OUT_SOLVED] = 1.0 if solved else 0.0
    return apply_plan(plan, ist, solved, x, u_prev, du_max, u_max, work, o_yfree, o_srsp, out)


class LTVMPC:
    """Condensed LTV-MPC of one axis; the QP solver backend is set up once and updated every period."""

    def __init__(self, model: AxisModel, params: MPCParams, ts: float, friction_at_state: bool = False):
        params.validate()
        if not (math.isfinite(ts) and ts > 0):
            raise ValueError(f"period must be > 0 s, got {ts!r}")
        self.model, self.params, self.ts = model, params, float(ts)
        self.friction_at_state = bool(friction_at_state)
        lay = QPLayout(params.Np, params.Nc)
        self.layout = lay
        """Sizes, rows, pattern and workspace of the QP."""
        self._pat = lay.pattern
        n, m = lay.n, lay.m
        self.n_var, self.n_con = n, m
        self._work = np.zeros(lay.size + LIN_SCRATCH)
        w, lw = self._work, lay.work
        self._px, self._q, self._ax = w[lw["px"]], w[lw["q"]], w[lw["ax"]]
        self._l, self._u = w[lw["l"]], w[lw["u"]]
        self._yfree, self._srsp = w[lw["yfree"]], w[lw["srsp"]]
        self._n_fin, self._l_off = lay.size, lw["l"].start
        cfg = QPSettingSlot.pack(NP=params.Np, NC=params.Nc, Q=params.Q, R=params.R, S=params.S,
                                 RHO=params.rho, ULIM=params.u_max * 1e3, DULIM=params.du_max * 1e3,
                                 YMIN=params.y_min, YMAX=params.y_max, FRIC=float(self.friction_at_state),
                                 TS=self.ts, NSUB=params.nsub)
        self._cfg = cfg
        self._ws = np.zeros(n)
        self.backend = make_backend(params.solver, self._pat, n, m, params)
        self._info = {"qp_status": "not_solved", "fallback": None, "osqp_solve_time_s": 0.0,
                      "osqp_run_time_s": 0.0, "osqp_wall_s": 0.0, "iterations": 0, "predicted_y1": 0.0}
        self._info_wall: float | None = None
        """Wall time of the last compiled period whose outcome is not yet in ``_info`` (None: it is)."""
        self.plan = np.zeros(params.Nc)
        """Last accepted plan dU in A."""
        self._ist = np.zeros(3, dtype=np.int64)
        """PLAN_LEFT, PLAN_FALLBACKS, PLAN_SOLVES (compiled code updates them in place)."""
        self._out = np.zeros(OUT_SIZE)
        o = _work_offsets(params.Np, params.Nc)
        self._o_px, self._o_q, self._o_ax, self._o_yfree, self._o_srsp = o[0], o[1], o[2], o[5], o[6]
        self._compiled_args: tuple | None = None
        self.qp_hook: Callable[[LTVMPC], None] | None = None
        """Called with the MPC after each QP is built and before it is checked and solved (offline
        studies: scripts/bench_qp.py captures the QPs, the tests inject bad ones); None in service."""

    def qp_arrays(self) -> dict[str, np.ndarray]:
        """The current QP as dense arrays (copies): P (symmetric), q, A, l, u in OSQP's form."""
        import scipy.sparse as sp
        p_rows, p_ptr, a_rows, a_ptr = self._pat
        n, m = self.n_var, self.n_con
        pu = sp.csc_matrix((self._px.copy(), p_rows, p_ptr), shape=(n, n)).toarray()
        return {"P": pu + np.triu(pu, 1).T, "q": self._q.copy(),
                "A": sp.csc_matrix((self._ax.copy(), a_rows, a_ptr), shape=(m, n)).toarray(),
                "l": self._l.copy(), "u": self._u.copy()}

    @property
    def fallbacks(self) -> int:
        """QP failures so far (the fallback was applied)."""
        return int(self._ist[PLAN_FALLBACKS])

    @property
    def solves(self) -> int:
        """QPs built so far."""
        return int(self._ist[PLAN_SOLVES])

    def reset(self) -> None:
        """Forget the plan (the solver and its sparsity stay)."""
        self.plan[:] = 0.0
        self._ist[PLAN_LEFT] = 0

    def solve(self, x0: np.ndarray, z4: float, u_prev: float, p1: float, p2: float,
              w_seq: np.ndarray, ref: np.ndarray) -> float:
        """Optimal increment du_0 (A) for this period; sets ``last_info``.

        ``x0`` = [z1, z2, z3] (ESO), ``z4`` lumped disturbance (x3' units), ``u_prev`` the
        effective current of the last period (A), ``w_seq`` the known disturbance at
        t_k .. t_k+(Np-1) Ts, ``ref`` the reference at t_k .. t_k+Np Ts.
        """
        t0 = time.perf_counter()
        if self.compiled_ready():
            # the whole period in one compiled call (build, DAQP through its C API, plan)
            du = mpc_period(self.model.pv, self._cfg, x0, float(z4), float(u_prev), float(p1), float(p2),
                            w_seq, ref, *self.compiled_args())
            self.finish_compiled(time.perf_counter() - t0)
            self._fill_compiled_info()         # a caller may hold the dict: fill it now
        else:
            du = self._solve_stepwise(x0, z4, u_prev, p1, p2, w_seq, ref)
            self._finish_info(time.perf_counter() - t0)
        return du

    @property
    def last_info(self) -> dict:
        """Diagnostics of the last solve (one dict, refilled in place). The 'osqp_*' keys (names kept
        for the controller's diagnostics) hold the selected backend's own solve time and its run time:
        the backend's call (update + solve) in the stepwise path, the whole compiled period (build,
        solve, plan) in the compiled one; 'osqp_wall_s' is the whole period's call in both. After a
        compiled period the dict is filled from its ``out`` vector when first read, not every period
        (:meth:`finish_compiled`)."""
        if self._info_wall is not None:
            self._fill_compiled_info()
        return self._info

    def compiled_ready(self) -> bool:
        """True when a period can run as one compiled call (:func:`mpc_period`): the DAQP backend with
        its workspace set up (by the first, stepwise solve) and no ``qp_hook``."""
        be = self.backend
        return self.qp_hook is None and type(be) is DaqpBackend and be._ws.ready

    def compiled_args(self) -> tuple:
        """The arguments of :func:`mpc_period` after ``ref``: this MPC's and its backend's arrays, which
        live as long as they do (only once :meth:`compiled_ready`)."""
        if self._compiled_args is None:
            be, pr = self.backend, self.params
            ws = be._ws
            self._compiled_args = (
                self._work, self._n_fin, self._l_off, self.n_con, self._o_px, self._o_q, self._o_ax,
                self._o_yfree, self._o_srsp, be.p_rows, be.p_ptr, be.a_rows, be.a_ptr, be.h, be.ag, be.f,
                be.bu, be.bl, be.sense, be._xs, be.x, be.addrs, ws.res_i32, ws.res_f64, self.plan, self._ist,
                pr.du_max, pr.u_max, self._out)
        return self._compiled_args

    def finish_compiled(self, wall: float) -> None:
        """A compiled :func:`mpc_period` (here or inside the controller's compiled period) took ``wall``
        seconds: its outcome is in ``_out``, and :attr:`last_info` reads it from there when asked."""
        self._info_wall = wall

    def _fill_compiled_info(self) -> None:
        out, li, be, wall = self._out, self._info, self.backend, self._info_wall
        self._info_wall = None
        if out[OUT_INPUTS_OK] != 0.0:
            be.read_out(out)
            li["qp_status"], li["iterations"] = be.status, be.iterations
            li["osqp_solve_time_s"] = be.solve_time_s
        else:
            li["qp_status"], li["iterations"], li["osqp_solve_time_s"] = "invalid_qp", 0, 0.0
        li["osqp_run_time_s"] = wall
        self._finish_info(wall)

    def _finish_info(self, wall: float) -> None:
        li, out = self._info, self._out
        li["fallback"] = FALLBACKS[int(out[OUT_FALLBACK])]
        li["osqp_wall_s"] = wall
        li["predicted_y1"] = float(out[OUT_PREDICTED_Y1])

    def _solve_stepwise(self, x0, z4, u_prev, p1, p2, w_seq, ref) -> float:
        """The period in steps (the first DAQP solve sets its workspace up; OSQP; a ``qp_hook``)."""
        pr = self.params
        nc = pr.Nc
        ok_inputs = build_qp(self.model.pv, self._cfg, x0, float(z4), float(u_prev), float(p1), float(p2),
                             w_seq, ref, self._work)
        if self.qp_hook is not None:
            self.qp_hook(self)
            ok_inputs = check_qp(self._work, self._n_fin, self._l_off, self.n_con)
        status = "invalid_qp"
        solved = False
        qp_time = 0.0
        qp_run = 0.0
        iters = 0
        be = self.backend
        if ok_inputs:
            ws = self._ws
            ws[: nc - 1] = self.plan[1:]
            ws[: nc - 1] *= 1e3
            ws[nc - 1:] = 0.0
            solved = be.solve(self._px, self._q, self._ax, self._l, self._u, ws)
            status, qp_time, qp_run, iters = be.status, be.solve_time_s, be.run_time_s, be.iterations
        du = apply_plan(self.plan, self._ist, solved, be.x, float(u_prev), pr.du_max, pr.u_max, self._work,
                        self._o_yfree, self._o_srsp, self._out)
        self._info_wall = None
        li = self._info
        li["qp_status"], li["iterations"] = status, iters
        li["osqp_solve_time_s"], li["osqp_run_time_s"] = qp_time, qp_run
        return du
