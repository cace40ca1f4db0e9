"""LTV-MPC with OSQP (default) or the dense QP solver DAQP (SPEC 4.2; paper 3.1).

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

The QP is filled in OSQP's sparse form (fixed pattern); the solver backend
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
from numba import njit

from . import kernels as K
from .model import AxisModel
from .qp_backends import SOLVERS, make_backend

_INF = 1e30
_SLACK_SCALE = 1e-3   # eps = _SLACK_SCALE * s: slack variable s in mrad / mm (QP conditioning)


@dataclass(frozen=True)
class MPCParams:
    """LTV-MPC tuning (SPEC 4.2). Weights: y in rad or m, u and du in mA."""

    Np: int = 10
    """Prediction horizon, samples."""
    Nc: int = 3
    """Control horizon, samples (1 <= Nc <= Np)."""
    Q: float = 2e12
    """Output weight, 1/(rad^2) or 1/(m^2)."""
    R: float = 8e4
    """Increment weight, 1/mA^2."""
    S: float = 1100.0
    """Input weight, 1/mA^2."""
    rho: float = 1e15
    """Slack weight of the softened output limits, 1/(rad^2) or 1/(m^2)."""
    u_max: float = 0.019
    """Limit on the effective current, A (valve limit minus the dead-zone offset)."""
    du_max: float = 0.005
    """Increment limit per period, A (SPEC 4.2: 5 mA)."""
    y_min: float = 0.0
    """Lower output limit, rad or m."""
    y_max: float = 2.0
    """Upper output limit, rad or m."""
    nsub: int = 4
    """RK4 sub-steps of the nonlinear one-step prediction."""
    eps_abs: float = 1e-7
    """OSQP absolute tolerance."""
    eps_rel: float = 1e-7
    """OSQP relative tolerance."""
    max_iter: int = 1000
    """Iteration limit of the QP solver; reaching it counts as a failed solve (fallback)."""
    solver: str = SOLVERS[0]
    """QP solver backend: 'osqp' (ADMM) or 'daqp' (dense dual active set), qp_backends.py."""

    def validate(self, prefix: str = "mpc") -> MPCParams:
        def bad(msg: str) -> None:
            raise ValueError(f"{prefix}: {msg}")

        for name in ("Np", "Nc", "nsub", "max_iter"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 1:
                bad(f"{name} must be an integer >= 1, got {v!r}")
        if self.Nc > self.Np:
            bad(f"Nc must be <= Np (control horizon inside the prediction horizon), got Nc={self.Nc}, "
                f"Np={self.Np}")
        for name in ("Q", "R", "S", "rho"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                bad(f"weight {name} must be a finite number >= 0, got {v!r}")
        if self.Q <= 0:
            bad(f"Q must be > 0 (else the controller does not track), got {self.Q!r}")
        if self.R <= 0 and self.S <= 0:
            bad("R and S cannot both be 0 (the QP would be unbounded in the control moves)")
        if self.rho <= 0:
            bad(f"rho must be > 0 (slack of the softened output limits), got {self.rho!r}")
        for name in ("u_max", "du_max", "eps_abs", "eps_rel"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                bad(f"{name} must be a finite number > 0, got {v!r}")
        if self.solver not in SOLVERS:
            bad(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if not (math.isfinite(self.y_min) and math.isfinite(self.y_max) and self.y_min < self.y_max):
            bad(f"need y_min < y_max, got {self.y_min!r}, {self.y_max!r}")
        return self


def _patterns(np_: int, nc: int):
    """CSC patterns (row indices, column pointers) of P (upper) and A."""
    n = nc + 1
    # P: dense upper triangle of the dU block + the slack diagonal
    p_rows, p_ptr = [], [0]
    for col in range(nc):
        p_rows.extend(range(col + 1))
        p_ptr.append(len(p_rows))
    p_rows.append(nc)
    p_ptr.append(len(p_rows))
    # A rows: [0, nc) du bounds; [nc, 2nc) u bounds; [2nc, 2nc+np) y upper;
    # [2nc+np, 2nc+2np) y lower; last eps >= 0
    a_rows, a_ptr = [], [0]
    for j in range(nc):
        a_rows.append(j)
        a_rows.extend(nc + m for m in range(j, nc))
        a_rows.extend(2 * nc + i for i in range(j, np_))
        a_rows.extend(2 * nc + np_ + i for i in range(j, np_))
        a_ptr.append(len(a_rows))
    a_rows.extend(2 * nc + i for i in range(np_))
    a_rows.extend(2 * nc + np_ + i for i in range(np_))
    a_rows.append(2 * nc + 2 * np_)
    a_ptr.append(len(a_rows))
    m_rows = 2 * nc + 2 * np_ + 1
    return (np.array(p_rows, dtype=np.int64), np.array(p_ptr, dtype=np.int64),
            np.array(a_rows, dtype=np.int64), np.array(a_ptr, dtype=np.int64), n, m_rows)


# layout of the constant settings vector passed to build_qp (one array: few numba arguments)
C_NP, C_NC, C_Q, C_R, C_S, C_RHO, C_ULIM, C_DULIM, C_YMIN, C_YMAX, C_FRIC, C_TS, C_NSUB = range(13)


def work_layout(np_: int, nc: int, n_px: int, n_ax: int) -> dict[str, slice]:
    """Slices of the one workspace array that build_qp fills (contiguous views for OSQP)."""
    n, m = nc + 1, 2 * nc + 2 * np_ + 1
    sizes = (("px", n_px), ("q", n), ("ax", n_ax), ("l", m), ("u", m), ("yfree", np_), ("srsp", np_))
    out, k = {}, 0
    for name, size in sizes:
        out[name] = slice(k, k + size)
        k += size
    out["size"] = slice(0, k)
    return out


@njit(cache=True)
def build_qp(pv, cfg, x0, z4, u_prev, p1, p2, w_seq, ref, work):
    """Fill the QP vectors (OSQP form: Px, q, Ax, l, u) of one period into ``work``.

    Layout of ``work``: :func:`work_layout`; settings in ``cfg`` (``C_*`` indices). Returns
    False if any number is non-finite or a bound pair is crossed (:func:`check_qp`; the QP is
    then not sent to the solver and the controller falls back). Units: u_prev in A; decision
    variables du in mA and the slack in mrad/mm.
    """
    np_ = int(cfg[C_NP])
    nc = int(cfg[C_NC])
    q_w, r_w, s_w, rho = cfg[C_Q], cfg[C_R], cfg[C_S], cfg[C_RHO]
    u_lim_ma, du_lim_ma = cfg[C_ULIM], cfg[C_DULIM]
    y_min, y_max = cfg[C_YMIN], cfg[C_YMAX]
    fric_state = cfg[C_FRIC] != 0.0
    ts = cfg[C_TS]
    nsub = int(cfg[C_NSUB])
    n_px = nc * (nc + 1) // 2 + 1
    n = nc + 1
    n_ax = 0
    for j in range(nc):
        n_ax += 1 + (nc - j) + 2 * (np_ - j)
    n_ax += 2 * np_ + 1
    m_rows = 2 * nc + 2 * np_ + 1
    o = 0
    px = work[o:o + n_px]
    o += n_px
    qv = work[o:o + n]
    o += n
    ax = work[o:o + n_ax]
    o += n_ax
    lv = work[o:o + m_rows]
    o += m_rows
    uv = work[o:o + m_rows]
    o += m_rows
    yfree = work[o:o + np_]
    o += np_
    srsp = work[o:o + np_]

    dist0 = z4 + w_seq[0]
    ac, bc = K.jacobian(pv, x0, u_prev, p1, p2, dist0, fric_state)
    bg = np.zeros((3, 2))
    for i in range(3):
        bg[i, 0] = bc[i]
    bg[2, 1] = 1.0
    ad, bgd = K.zoh(ac, bg, ts)
    bd = bgd[:, 0].copy()
    gd = bgd[:, 1].copy()
    xn = K.rk4_step(pv, x0, u_prev, p1, p2, dist0, fric_state, ts, nsub)
    de = np.empty(3)
    for i in range(3):
        acc = xn[i] - bd[i] * u_prev
        for j in range(3):
            acc -= ad[i, j] * x0[j]
        de[i] = acc
    # free response (u held at u_prev) and step response per mA
    x = x0.copy()
    xt = np.empty(3)
    for i in range(np_):
        wi = w_seq[i] - w_seq[0]
        for r in range(3):
            acc = bd[r] * u_prev + de[r] + gd[r] * wi
            for c in range(3):
                acc += ad[r, c] * x[c]
            xt[r] = acc
        x[:] = xt
        yfree[i] = x[0]
    h = bd * 1e-3
    accv = np.zeros(3)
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
    k = 0
    for col in range(nc):
        for row in range(col + 1):
            acc = 0.0
            for i in range(col, np_):
                acc += srsp[i - row] * srsp[i - col]
            px[k] = q_w * acc + s_w * (nc - col) + (r_w if row == col else 0.0)
            k += 1
    px[k] = rho * _SLACK_SCALE * _SLACK_SCALE
    for j in range(nc):
        acc = 0.0
        for i in range(j, np_):
            acc += srsp[i - j] * (yfree[i] - ref[i + 1])
        qv[j] = q_w * acc + s_w * u_prev_ma * (nc - j)
    qv[nc] = 0.0
    # constraint values in the CSC order of _patterns
    k = 0
    for j in range(nc):
        ax[k] = 1.0                  # du bound
        k += 1
        for _m in range(j, nc):      # u bounds
            ax[k] = 1.0
            k += 1
        for i in range(j, np_):      # y upper
            ax[k] = srsp[i - j]
            k += 1
        for i in range(j, np_):      # y lower
            ax[k] = srsp[i - j]
            k += 1
    for _i in range(np_):
        ax[k] = -_SLACK_SCALE
        k += 1
    for _i in range(np_):
        ax[k] = _SLACK_SCALE
        k += 1
    ax[k] = 1.0
    for j in range(nc):
        lv[j] = -du_lim_ma
        uv[j] = du_lim_ma
        lv[nc + j] = -u_lim_ma - u_prev_ma
        uv[nc + j] = u_lim_ma - u_prev_ma
    for i in range(np_):
        lv[2 * nc + i] = -_INF
        uv[2 * nc + i] = y_max - yfree[i]
        lv[2 * nc + np_ + i] = y_min - yfree[i]
        uv[2 * nc + np_ + i] = _INF
    lv[2 * nc + 2 * np_] = 0.0
    uv[2 * nc + 2 * np_] = _INF
    return check_qp(work, o + np_, o - np_ - 2 * m_rows, m_rows)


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


class LTVMPC:
    """Condensed LTV-MPC of one axis; the QP solver backend is set up once and updated every period."""

    def __init__(self, model: AxisModel, params: MPCParams, ts: float, friction_at_state: bool = False):
        params.validate()
        if not (math.isfinite(ts) and ts > 0):
            raise ValueError(f"period must be > 0 s, got {ts!r}")
        self.model, self.params, self.ts = model, params, float(ts)
        self.friction_at_state = bool(friction_at_state)
        p_rows, p_ptr, a_rows, a_ptr, n, m = _patterns(params.Np, params.Nc)
        self._pat = (p_rows, p_ptr, a_rows, a_ptr)
        self.n_var, self.n_con = n, m
        lay = work_layout(params.Np, params.Nc, p_rows.size, a_rows.size)
        self._work = np.zeros(lay["size"].stop)
        w = self._work
        self._px, self._q, self._ax = w[lay["px"]], w[lay["q"]], w[lay["ax"]]
        self._l, self._u = w[lay["l"]], w[lay["u"]]
        self._yfree, self._srsp = w[lay["yfree"]], w[lay["srsp"]]
        self._n_fin, self._l_off = lay["srsp"].stop, lay["l"].start
        cfg = np.zeros(13)
        cfg[C_NP], cfg[C_NC], cfg[C_Q], cfg[C_R], cfg[C_S], cfg[C_RHO] = (
            params.Np, params.Nc, params.Q, params.R, params.S, params.rho)
        cfg[C_ULIM], cfg[C_DULIM] = params.u_max * 1e3, params.du_max * 1e3
        cfg[C_YMIN], cfg[C_YMAX] = params.y_min, params.y_max
        cfg[C_FRIC], cfg[C_TS], cfg[C_NSUB] = float(self.friction_at_state), self.ts, params.nsub
        self._cfg = cfg
        self._ws = np.zeros(n)
        self.backend = make_backend(params.solver, self._pat, n, m, params)
        self.last_info = {"qp_status": "not_solved", "fallback": None, "osqp_solve_time_s": 0.0,
                          "osqp_run_time_s": 0.0, "osqp_wall_s": 0.0, "iterations": 0, "predicted_y1": 0.0}
        """Diagnostics of the last solve. The 'osqp_*' keys (names kept for the controller's
        diagnostics) hold the selected backend's own solve time and its run time (update + solve)."""
        self.plan = np.zeros(params.Nc)
        """Last accepted plan dU in A."""
        self._plan_left = 0
        self.fallbacks = 0
        self.solves = 0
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

    def reset(self) -> None:
        """Forget the plan (the solver and its sparsity stay)."""
        self.plan[:] = 0.0
        self._plan_left = 0

    def solve(self, x0: np.ndarray, z4: float, u_prev: float, p1: float, p2: float,
              w_seq: np.ndarray, ref: np.ndarray) -> float:
        """Optimal increment du_0 (A) for this period; sets ``last_info``.

        ``x0`` = [z1, z2, z3] (ESO), ``z4`` lumped disturbance (x3' units), ``u_prev`` the
        effective current of the last period (A), ``w_seq`` the known disturbance at
        t_k .. t_k+(Np-1) Ts, ``ref`` the reference at t_k .. t_k+Np Ts.
        """
        pr = self.params
        nc = pr.Nc
        ok_inputs = build_qp(self.model.pv, self._cfg, x0, float(z4), float(u_prev), float(p1), float(p2),
                             w_seq, ref, self._work)
        if self.qp_hook is not None:
            self.qp_hook(self)
            ok_inputs = check_qp(self._work, self._n_fin, self._l_off, self.n_con)
        t0 = time.perf_counter()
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
        self.solves += 1
        if solved:
            self.plan[:] = be.x[:nc]
            self.plan *= 1e-3
            self._plan_left = nc
            du = float(self.plan[0])
            fallback = None
        else:
            self.fallbacks += 1
            if self._plan_left > 1:
                self.plan[:-1] = self.plan[1:].copy()
                self.plan[-1] = 0.0
                self._plan_left -= 1
                du = float(self.plan[0])
                fallback = "shifted_plan"
            else:
                self.plan[:] = 0.0
                self._plan_left = 0
                du = 0.0
                fallback = "hold"
        du = min(max(du, -pr.du_max), pr.du_max)
        u_new = min(max(u_prev + du, -pr.u_max), pr.u_max)
        li = self.last_info
        li["qp_status"], li["fallback"], li["iterations"] = status, fallback, iters
        li["osqp_solve_time_s"], li["osqp_run_time_s"] = qp_time, qp_run
        li["osqp_wall_s"] = time.perf_counter() - t0
        li["predicted_y1"] = float(self._yfree[0] + self._srsp[0] * du * 1e3)
        return u_new - u_prev
