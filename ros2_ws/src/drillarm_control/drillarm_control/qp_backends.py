"""QP solver backends of the LTV-MPC (SPEC 4.2): DAQP (dense, dual active set) and OSQP (ADMM).

Both solve the same condensed QP that :func:`drillarm_control.ltv_mpc.build_qp` fills, in
OSQP's form

    min 1/2 x' P x + q' x   s.t.  l <= A x <= u,      x = [du_0 .. du_{Nc-1} (mA), s (slack)],

with the rows and the CSC pattern of :class:`drillarm_control.ltv_mpc.QPLayout`: Nc du bounds,
Nc u bounds, Np y upper, Np y lower, s >= 0 (du rows first, the slack row last). Each backend
takes the numbers as the solver wants them:

* **daqp** (default): the first Nc rows and the last row are plain bounds of the variables, so
  they become DAQP's *simple bounds* (no row of A, no multiplication in the dual); the other
  Nc + 2 Np rows are the dense general constraints. H is dense (Nc + 1)^2. The workspace is set
  up once through DAQP's C API (:mod:`daqp_c`, the calls ``daqp.Model`` makes, without its
  wrapper); every period H, f, A and the bounds are refilled in place and the LDP updated. Every solve
  starts from the empty working set (``sense`` all 0): the hot start from the previous working
  set (``update`` without ``sense``) made the lockstep graph differ from the offline simulator
  (not bit for bit, not even repeatable between graph runs) while a cold start reproduced it; on
  these QPs most solves take one or two iterations from cold anyway. DAQP's own soft constraints are
  not used: they give every softened row its own slack, while SPEC 4.2 has one slack shared by
  all output limits, so the two QPs differ whenever an output limit is violated.
* **osqp**: the sparse CSC data (fixed pattern, set up once, values updated every period),
  warm-started from the shifted previous plan, fixed adaptive-rho interval (deterministic).

A backend returns True only for a solution it certifies (DAQP exit flag 1, OSQP status
'solved') whose numbers are all finite; anything else is a failed solve that the MPC does not
apply (fallback, counted).
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from numba import njit, types

from . import daqp_c
from . import kernels as K

SOLVERS: tuple[str, ...] = ("daqp", "osqp")
"""Values of the ``mpc.solver`` setting; the first is the default. DAQP (cold-started) is the
default: it solves these small dense QPs exactly and the whole step is faster (README, Benchmarks);
OSQP is kept for comparison."""

DAQP_INF = 1e30
"""DAQP's infinity (bounds at or beyond it are treated as absent), the same as OSQP's."""
DAQP_PRIMAL_TOL = 1e-9
"""Largest accepted constraint violation: in mA for the du bounds, and for the general rows in the
units of the row scaled to unit norm (``scatter_dense``), i.e. at most ~4e-9 mA on a u row and
~1e-12 rad or m on a y row; far below anything that matters (y limits are mm/mrad wide)."""
DAQP_DUAL_TOL = 1e-12
"""Smallest multiplier counted as negative (DAQP's default)."""


@njit(cache=True)
def scatter_dense(p_rows, p_ptr, a_rows, a_ptr, px, ax, lv, uv, h, ag, bu, bl):
    """OSQP-form CSC data -> DAQP's dense form (in place, no allocation).

    h: (n, n) symmetric from the upper triangle in ``px``; ag: (m - nc - 1, n) general rows
    (OSQP rows nc .. m-2: the u and y rows), each divided by its 2-norm; bu/bl: n simple bounds
    (du rows 0..nc-1, then the slack row m-1) followed by the general rows' bounds, divided by
    the same norms. Row blocks: ``ltv_mpc.QPLayout.rows``
    (du rows first and the slack row last, so nc = n - 1 and m = l.size fix the split).
    """
    n = h.shape[0]
    nc = n - 1
    m = lv.size
    h[:, :] = 0.0
    ag[:, :] = 0.0
    for col in range(n):
        for k in range(p_ptr[col], p_ptr[col + 1]):
            r = p_rows[k]
            h[r, col] = px[k]
            h[col, r] = px[k]
        for k in range(a_ptr[col], a_ptr[col + 1]):
            r = a_rows[k]
            if nc <= r < m - 1:
                ag[r - nc, col] = ax[k]
    for j in range(nc):
        bu[j] = uv[j]
        bl[j] = lv[j]
    bu[nc] = uv[m - 1]
    bl[nc] = lv[m - 1]
    for r in range(nc, m - 1):
        i = r - nc
        # each general row scaled to unit 2-norm (bounds with it; an infinite bound stays infinite):
        # the y rows are ~1e-7 on du and 1e-3 on the slack, and unscaled DAQP declared such a
        # QP infeasible (a measurement beyond y_max) although the slack makes every QP feasible
        nrm = 0.0
        for col in range(n):
            nrm += ag[i, col] * ag[i, col]
        nrm = np.sqrt(nrm)
        if nrm > 0.0:
            for col in range(n):
                ag[i, col] /= nrm
        else:
            nrm = 1.0
        u_r, l_r = uv[r], lv[r]
        bu[n + i] = u_r / nrm if u_r < DAQP_INF else u_r
        bl[n + i] = l_r / nrm if l_r > -DAQP_INF else l_r


# DAQP's per-period C functions (registered by name in daqp_c); pointers passed as intp: the same
# register class and width as a pointer on the 64-bit ABIs. Declared here, in the module of the
# kernel that calls them, like the slots below: numba's cache is keyed by this file's source.
_daqp_update_ldp = types.ExternalFunction("daqp_update_ldp", types.int32(types.int32, types.intp, types.intp))
"""``int daqp_update_ldp(int mask, DAQPWorkspace* work, DAQPProblem* qp)``."""
_daqp_solve = types.ExternalFunction("daqp_solve", types.void(types.intp, types.intp))
"""``void daqp_solve(DAQPResult* res, DAQPWorkspace* work)``."""

ADDR_WORK, ADDR_QP, ADDR_RES, ADDR_MASK, ADDR_EXITFLAG, ADDR_ITER, ADDR_SOLVE_TIME = range(7)
ADDR_SIZE = 7
"""Slots of the ``addrs`` vector of :func:`daqp_solve_dense`, run-time values (:func:`daqp_addrs`):
the workspace, problem and result addresses, the update mask, and the indices of DAQPResult.exitflag
and .iter in the result read as int32 and of .solve_time read as float64."""


def daqp_addrs(ws) -> np.ndarray:
    """The ``addrs`` vector of a set-up :class:`daqp_c.Workspace`."""
    a = np.zeros(ADDR_SIZE, dtype=np.intp)
    a[ADDR_WORK], a[ADDR_QP], a[ADDR_RES], a[ADDR_MASK] = ws.p_work, ws.p_qp, ws.p_res, daqp_c.UPDATE_ALL
    a[ADDR_EXITFLAG], a[ADDR_ITER], a[ADDR_SOLVE_TIME] = (daqp_c.RES_EXITFLAG_I32, daqp_c.RES_ITER_I32,
                                                          daqp_c.RES_SOLVE_TIME_F64)
    return a


DAQP_SOLVED, DAQP_NOT_OPTIMAL, DAQP_NON_FINITE, DAQP_UPDATE_FAILED = 0, 1, 2, 3
"""Outcome codes of :func:`daqp_solve_dense` (the backend's ``status``: 'solved',
'daqp_exitflag(flag)', 'non_finite', 'update_failed(flag)')."""
DAQP_OUT_CODE, DAQP_OUT_FLAG, DAQP_OUT_ITER, DAQP_OUT_SOLVE_TIME = 0, 1, 2, 3
DAQP_OUT_SIZE = 4
"""Slots of the ``out`` vector of :func:`daqp_solve_dense`: code, DAQP flag, iterations, DAQP's
solve time (s)."""


@njit(cache=True)
def daqp_solve_dense(p_rows, p_ptr, a_rows, a_ptr, px, q, ax, lv, uv, h, ag, f, bu, bl, sense, xs, x,
                     addrs, res_i32, res_f64, out):
    """One period of the set-up DAQP workspace, compiled (no Python object, no allocation).

    Scatter the OSQP-form QP into the workspace's dense arrays, cold start (sense 0), update the
    LDP and solve through the C API (:mod:`daqp_c`), as :class:`DaqpBackend` does; ``x`` takes the
    solution only when it is certified and finite. Returns True for an accepted solution; ``out``
    gets :data:`DAQP_OUT_CODE` and the rest.
    """
    scatter_dense(p_rows, p_ptr, a_rows, a_ptr, px, ax, lv, uv, h, ag, bu, bl)
    n = f.size
    for i in range(n):
        f[i] = q[i]
    for i in range(sense.size):
        sense[i] = 0                   # cold start (module docstring)
    flag = _daqp_update_ldp(np.int32(addrs[ADDR_MASK]), addrs[ADDR_WORK], addrs[ADDR_QP])
    if flag < 0:
        out[DAQP_OUT_CODE], out[DAQP_OUT_FLAG], out[DAQP_OUT_ITER], out[DAQP_OUT_SOLVE_TIME] = (
            DAQP_UPDATE_FAILED, flag, 0.0, 0.0)
        return False
    _daqp_solve(addrs[ADDR_RES], addrs[ADDR_WORK])
    return daqp_accept(xs, x, addrs, res_i32, res_f64, out)


@njit(cache=True)
def daqp_accept(xs, x, addrs, res_i32, res_f64, out):
    """The outcome of a DAQP solve from its result struct into ``out``; ``x`` takes the solution ``xs``
    only when it is certified (exit flag 1) and finite. True for an accepted solution."""
    flag = res_i32[addrs[ADDR_EXITFLAG]]
    out[DAQP_OUT_FLAG] = flag
    out[DAQP_OUT_ITER] = res_i32[addrs[ADDR_ITER]]
    out[DAQP_OUT_SOLVE_TIME] = res_f64[addrs[ADDR_SOLVE_TIME]]
    if flag != 1:
        out[DAQP_OUT_CODE] = DAQP_NOT_OPTIMAL
        return False
    if not K.all_finite(xs, xs.size):
        out[DAQP_OUT_CODE] = DAQP_NON_FINITE
        return False
    for i in range(xs.size):
        x[i] = xs[i]
    out[DAQP_OUT_CODE] = DAQP_SOLVED
    return True


def daqp_status(out) -> str:
    """The backend status text of a :func:`daqp_solve_dense` outcome."""
    code, flag = int(out[DAQP_OUT_CODE]), int(out[DAQP_OUT_FLAG])
    if code == DAQP_SOLVED:
        return "solved"
    if code == DAQP_NON_FINITE:
        return "non_finite"
    if code == DAQP_UPDATE_FAILED:
        return f"update_failed({flag})"
    return f"daqp_exitflag({flag})"


class QPBackend:
    """Interface: ``solve(px, q, ax, l, u, warm)`` -> ok; fills x, status, solve_time_s, run_time_s,
    iterations. ``warm``: the shifted previous plan in the decision units (used by OSQP)."""

    name = ""

    def __init__(self, pattern: tuple, n: int, m: int, params) -> None:
        self.p_rows, self.p_ptr, self.a_rows, self.a_ptr = pattern
        self.n, self.m, self.params = n, m, params
        self.x = np.zeros(n)
        self.status = "not_solved"
        self.solve_time_s = 0.0
        self.run_time_s = 0.0
        self.iterations = 0

    def solve(self, px, q, ax, lv, uv, warm) -> bool:  # pragma: no cover - interface
        raise NotImplementedError


class DaqpBackend(QPBackend):
    """Dense dual active-set solver DAQP through its C API (:mod:`daqp_c`), workspace set up once,
    cold start every period."""

    name = "daqp"

    def __init__(self, pattern: tuple, n: int, m: int, params) -> None:
        super().__init__(pattern, n, m, params)
        from .daqp_c import Workspace
        self.h = np.zeros((n, n))
        self.ag = np.zeros((m - n, n))
        self.f = np.zeros(n)
        self.bu = np.zeros(m)
        self.bl = np.zeros(m)
        self.sense = np.zeros(m, dtype=np.int32)
        self._xs = np.zeros(n)                  # DAQP writes its solution here; x keeps the last accepted one
        self._ws = Workspace(self.h, self.f, self.ag, self.bu, self.bl, self.sense, self._xs,
                             self._settings())
        self.addrs = daqp_addrs(self._ws)
        """The workspace as :func:`daqp_solve_dense` takes it (:data:`ADDR_WORK` ...)."""
        self.out = np.zeros(DAQP_OUT_SIZE)
        """The last solve's outcome (:data:`DAQP_OUT_CODE` ...)."""

    def _settings(self) -> dict:
        # eps_prox 0: H is positive definite (Q > 0, R + S > 0, rho > 0; MPCParams.validate), so no
        # proximal outer iterations; no time limit (the result must not depend on the machine's speed)
        return {"primal_tol": DAQP_PRIMAL_TOL, "dual_tol": DAQP_DUAL_TOL, "iter_limit": self.params.max_iter,
                "time_limit": 0.0, "eps_prox": 0.0}

    def solve(self, px, q, ax, lv, uv, warm) -> bool:
        t0 = time.perf_counter()
        ws = self._ws
        if not ws.ready:
            scatter_dense(self.p_rows, self.p_ptr, self.a_rows, self.a_ptr, px, ax, lv, uv,
                          self.h, self.ag, self.bu, self.bl)
            self.f[:] = q
            flag = ws.setup()
            if flag < 0:
                self.status, self.iterations, self.solve_time_s = f"setup_failed({flag})", 0, 0.0
                self.run_time_s = time.perf_counter() - t0
                return False
            ws.solve()
            ok = daqp_accept(self._xs, self.x, self.addrs, ws.res_i32, ws.res_f64, self.out)
        else:
            ok = self.solve_compiled(px, q, ax, lv, uv)
        self.run_time_s = time.perf_counter() - t0
        self.read_out(self.out)
        return ok

    def solve_compiled(self, px, q, ax, lv, uv) -> bool:
        """:func:`daqp_solve_dense` on this backend's workspace (set up); ``read_out`` fills the fields."""
        ws = self._ws
        return daqp_solve_dense(self.p_rows, self.p_ptr, self.a_rows, self.a_ptr, px, q, ax, lv, uv,
                                self.h, self.ag, self.f, self.bu, self.bl, self.sense, self._xs, self.x,
                                self.addrs, ws.res_i32, ws.res_f64, self.out)

    def read_out(self, out: np.ndarray) -> None:
        """status, iterations and solve_time_s from a solve's ``out`` (:data:`DAQP_OUT_CODE` ...)."""
        self.status = daqp_status(out)
        self.iterations = int(out[DAQP_OUT_ITER])
        self.solve_time_s = float(out[DAQP_OUT_SOLVE_TIME])


class OsqpBackend(QPBackend):
    """OSQP, set up once with the fixed sparsity; numeric values updated, warm start from the plan."""

    name = "osqp"

    def __init__(self, pattern: tuple, n: int, m: int, params) -> None:
        super().__init__(pattern, n, m, params)
        self._solver = None
        self._raw = None

    def _setup(self, px, q, ax, lv, uv) -> None:
        import osqp
        n, m = self.n, self.m
        pm = sp.csc_matrix((px.copy(), self.p_rows, self.p_ptr), shape=(n, n))
        am = sp.csc_matrix((ax.copy(), self.a_rows, self.a_ptr), shape=(m, n))
        s = osqp.OSQP()
        s.setup(pm, q.copy(), am, lv.copy(), uv.copy(), verbose=False,
                eps_abs=self.params.eps_abs, eps_rel=self.params.eps_rel, max_iter=self.params.max_iter,
                polishing=False, warm_starting=True, adaptive_rho=True, adaptive_rho_interval=25,
                check_termination=5, scaling=10)
        self._solver = s
        # The osqp 1.x Python wrapper spends ~15 us per period in update()/solve() on argument
        # checks, derivative caches and an info namespace; the extension object underneath takes
        # the same arrays directly. Use it when present (same solver, same numbers).
        raw = getattr(s, "_solver", None)
        if all(hasattr(raw, a) for a in ("update_data_vec", "update_data_mat", "warm_start", "solve", "info",
                                          "solution")):
            self._raw = raw

    def solve(self, px, q, ax, lv, uv, warm) -> bool:
        if self._solver is None:
            self._setup(px, q, ax, lv, uv)
        elif self._raw is not None:
            self._raw.update_data_vec(q=q, l=lv, u=uv)
            self._raw.update_data_mat(P_x=px, P_i=None, A_x=ax, A_i=None)
        else:
            self._solver.update(q=q, l=lv, u=uv, Px=px, Ax=ax)
        if self._raw is not None:
            raw = self._raw
            raw.warm_start(warm, None)
            raw.solve()
            info = raw.info
            xs = raw.solution.x
        else:
            self._solver.warm_start(x=warm)
            res = self._solver.solve(raise_error=False)
            info, xs = res.info, res.x
        self.status = info.status
        self.solve_time_s = info.solve_time
        self.run_time_s = info.run_time
        self.iterations = info.iter
        ok = info.status_val == 1 and K.all_finite(xs, self.n)
        if ok:
            self.x[:] = xs[: self.n]
        elif info.status_val == 1:
            self.status = "non_finite"
        return ok


def make_backend(name: str, pattern: tuple, n: int, m: int, params) -> QPBackend:
    """The backend called ``name`` (one of :data:`SOLVERS`)."""
    if name == "daqp":
        return DaqpBackend(pattern, n, m, params)
    if name == "osqp":
        return OsqpBackend(pattern, n, m, params)
    raise ValueError(f"mpc.solver must be one of {SOLVERS}, got {name!r}")
