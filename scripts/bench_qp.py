#!/usr/bin/env python3
"""QP solver study of the LTV-MPC (issue: a dense QP solver made for small MPC problems).

1. Capture: the offline closed loop (:func:`drillarm_sim.simulate.simulate`) runs the shipped
   scenarios (paper_slew, paper_pitch, bolt_pattern) with a configuration (default: pltv_mpc and
   pltv_mpc_paper); a ``qp_hook`` on each axis' MPC copies every QP it builds (the OSQP-form
   vectors Px, q, Ax, l, u of :func:`drillarm_control.ltv_mpc.build_qp`). The loop runs with the
   solver given by ``--loop-solver`` (default osqp, today's controller). To keep the study short on
   a loaded machine the capture may be *subsampled*: ``--window`` consecutive QPs every ``--every``
   periods (contiguous windows, so warm/hot starts see the sequence they would see in service).
2. Solve side by side, per captured window in order: OSQP (the production backend, today's
   settings: set up once, values updated, warm start from the shifted previous solution), DAQP
   (the production backend: workspace set up once, updated every period, cold start),
   DAQP through ``daqp.solve`` (a fresh set-up each call), proxsuite (dense backend, box
   constraints, warm start from the previous result, eps 1e-7) and PIQP (dense, eps 1e-7).
   Time = CPU time of this thread in the call that updates and solves
   (``time.thread_time``: a shared machine's preemptions are left out), us.
3. Reference: the exact solution of the active set read off DAQP's answer, computed with numpy
   and certified by every KKT condition (:func:`reference`); a QP whose candidate set fails the
   check gets no reference (counted) instead of a copied answer.

Prints a markdown table: per capture set and solver, QPs, median / p99 time, failures (not
certified solved, or non-finite), max |du_0 - du_0 ref| in mA over the QPs that the solver solved.

Usage: python scripts/bench_qp.py [--configs pltv_mpc pltv_mpc_paper] [--scenarios ...]
       [--every 1000 --window 200] [--seconds 40]
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np
from drillarm_control.configs import load_config, make_controller
from drillarm_control.ltv_mpc import LTVMPC
from drillarm_control.qp_backends import DaqpBackend, OsqpBackend, scatter_dense
from drillarm_sim.simulate import simulate

SCENARIOS = ("paper_slew", "paper_pitch", "bolt_pattern")


def with_solver(config: str, solver: str):
    """The configuration ``config`` with mpc.solver = ``solver`` on every axis."""
    cfg = load_config(config)
    axes = {a: replace(ac, sections={**ac.sections, "mpc": replace(ac.sections["mpc"], solver=solver)})
            for a, ac in cfg.axes.items()}
    return replace(cfg, axes=axes)


def capture(scenario: str, config: str, loop_solver: str, every: int, window: int,
            seconds: float | None) -> dict[str, dict]:
    """Run the scenario offline and capture QP windows per axis: {axis: {'mpc', 'windows'}}."""
    cfg = with_solver(config, loop_solver)
    from drillarm_plant.scenarios import load_scenario
    sc = load_scenario(scenario)
    ctrls = {a: make_controller(a, cfg) for a in sc.axes if a in cfg.axes}
    out = {}
    for a, c in ctrls.items():
        mpc: LTVMPC = c.mpc
        store = {"mpc": mpc, "windows": [], "k": 0}

        def hook(m: LTVMPC, st=store) -> None:
            k = st["k"]
            st["k"] += 1
            if k % every < window:
                if k % every == 0 or not st["windows"]:
                    st["windows"].append([])
                n_work = m._l_off + 2 * m.n_con
                st["windows"][-1].append(m._work[:n_work].copy())

        mpc.qp_hook = hook
        out[a] = store
    simulate(sc, cfg, duration_s=seconds, controllers=ctrls)
    return out


def split(mpc: LTVMPC, w: np.ndarray):
    """Views (px, q, ax, l, u) of one captured work vector."""
    n_px, n, n_ax, m = mpc._px.size, mpc.n_var, mpc._ax.size, mpc.n_con
    o = np.cumsum([0, n_px, n, n_ax, m, m])
    return tuple(w[o[i]:o[i + 1]] for i in range(5))


class Dense:
    """DAQP's dense form of a QP (scatter_dense), also used for proxsuite and PIQP."""

    def __init__(self, mpc: LTVMPC):
        n, m = mpc.n_var, mpc.n_con
        self.pat = mpc._pat
        self.h, self.ag = np.zeros((n, n)), np.zeros((m - n, n))
        self.bu, self.bl = np.zeros(m), np.zeros(m)
        self.n = n

    def fill(self, px, ax, lv, uv):
        scatter_dense(*self.pat, px, ax, lv, uv, self.h, self.ag, self.bu, self.bl)
        return self


def reference(mpc: LTVMPC, qp, x_guess: np.ndarray) -> float | None:
    """du_0 (mA) of a certified exact solution; None when the KKT conditions do not hold.

    The active set is read off ``x_guess`` (rows within 1e-9 of a bound); the solution of that
    set's equality-constrained QP is computed with numpy (null-space method: x = x_p + Z y), and
    accepted only if it satisfies every KKT condition: primal feasible to 1e-9 of each bound's
    scale, multipliers (least squares from P x + q + A_act' lam = 0) of the right sign, and a
    stationarity residual below 1e-9 of |q|. So the reference does not trust the solver that
    gave the guess: a wrong guess is rejected, not copied.
    """
    import scipy.linalg
    import scipy.sparse as sp
    px, q, ax, lv, uv = qp
    p_rows, p_ptr, a_rows, a_ptr = mpc._pat
    n, m = mpc.n_var, mpc.n_con
    pu = sp.csc_matrix((px, p_rows, p_ptr), shape=(n, n)).toarray()
    pm = pu + np.triu(pu, 1).T
    am = sp.csc_matrix((ax, a_rows, a_ptr), shape=(m, n)).toarray()
    v = am @ x_guess
    span = 1e-9 * (1.0 + np.abs(v))
    up, lo = uv - v <= span, v - lv <= span
    act = np.flatnonzero(up | lo)
    if act.size:
        a_act = am[act]
        b = np.where(up[act], uv[act], lv[act])
        x_p = np.linalg.lstsq(a_act, b, rcond=None)[0]
        z = scipy.linalg.null_space(a_act)
        x = x_p + (z @ np.linalg.solve(z.T @ pm @ z, -z.T @ (pm @ x_p + q)) if z.shape[1] else 0.0)
        lam = np.linalg.lstsq(a_act.T, -(pm @ x + q), rcond=None)[0]
        resid = pm @ x + q + a_act.T @ lam
    else:
        x = np.linalg.solve(pm, -q)
        lam = np.zeros(0)
        resid = pm @ x + q
    w = am @ x
    tol = 1e-9 * (1.0 + np.abs(w))
    if np.any(w > uv + tol) or np.any(w < lv - tol):
        return None
    lam_tol = 1e-9 * (1.0 + (np.abs(lam).max() if lam.size else 0.0))
    if act.size and (np.any(lam[up[act] & ~lo[act]] < -lam_tol) or np.any(lam[lo[act] & ~up[act]] > lam_tol)):
        return None
    if np.abs(resid).max() > 1e-9 * (1.0 + np.abs(q).max()):
        return None
    return float(x[0])


def run_solvers(mpc: LTVMPC, windows: list[list[np.ndarray]]) -> dict[str, dict]:
    import daqp
    import piqp
    import proxsuite
    pr = mpc.params
    res: dict[str, dict] = {}

    def rec(name, t, ok, du0):
        r = res.setdefault(name, {"t": [], "fail": 0, "du0": []})
        r["t"].append(t)
        if ok:
            r["du0"].append(du0)
        else:
            r["fail"] += 1
            r["du0"].append(np.nan)

    dense = Dense(mpc)
    n, m = mpc.n_var, mpc.n_con
    for win in windows:
        osq = OsqpBackend(mpc._pat, n, m, pr)
        dq = DaqpBackend(mpc._pat, n, m, pr)
        pxs = proxsuite.proxqp.dense.QP(n, 0, m - n, True)
        pxs.settings.eps_abs, pxs.settings.eps_rel = 1e-7, 0.0
        pxs.settings.verbose = False
        pxs.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        pq = piqp.DenseSolver()
        pq.settings.eps_abs, pq.settings.eps_rel = 1e-7, 1e-7
        warm = np.zeros(n)
        sense = np.zeros(m, dtype=np.int32)
        first = True
        for w in win:
            px, q, ax, lv, uv = split(mpc, w)
            # OSQP, production backend (warm start: the previous solution shifted by one move)
            t0 = time.thread_time()
            ok = osq.solve(px, q, ax, lv, uv, warm)
            rec("osqp", time.thread_time() - t0, ok, osq.x[0])
            if ok:
                warm[: pr.Nc - 1] = osq.x[1:pr.Nc]
                warm[pr.Nc - 1:] = 0.0
            # DAQP, production backend (scatter into dense form included in the time)
            t0 = time.thread_time()
            ok = dq.solve(px, q, ax, lv, uv, warm)
            rec("daqp C API (backend)", time.thread_time() - t0, ok, dq.x[0])
            d = dense.fill(px, ax, lv, uv)
            # the same cold-started DAQP through the wheel's Python wrapper (the backend before it
            # called the C API): set up once, Model.update with every array and sense all 0
            t0 = time.thread_time()
            scatter_dense(*mpc._pat, px, ax, lv, uv, d.h, d.ag, d.bu, d.bl)
            cold = np.zeros(m, dtype=np.int32)
            if first:
                mdl = daqp.Model()
                mdl.settings = dq._settings()
                mdl.setup(d.h, q, d.ag, d.bu, d.bl, cold)
            else:
                mdl.update(H=d.h, f=q, A=d.ag, bupper=d.bu, blower=d.bl, sense=cold)
            x, _f, flag, _i = mdl.solve()
            rec("daqp.Model (wrapper)", time.thread_time() - t0, flag == 1 and np.all(np.isfinite(x)), x[0])
            # DAQP, fresh set-up every call (the measurement)
            t0 = time.thread_time()
            x, _f, flag, _i = daqp.solve(d.h, q, d.ag, d.bu, d.bl, np.zeros(m, dtype=np.int32),
                                         primal_tol=1e-9, eps_prox=0.0)
            rec("daqp.solve (fresh)", time.thread_time() - t0, flag == 1 and np.all(np.isfinite(x)), x[0])
            # DAQP, fresh set-up, hot start: the last working set passed as active in sense
            t0 = time.thread_time()
            x, _f, flag, info = daqp.solve(d.h, q, d.ag, d.bu, d.bl, sense, primal_tol=1e-9, eps_prox=0.0)
            lam = info["lam"]
            sense[:] = 0
            sense[lam > 0] = 1
            sense[lam < 0] = 3
            ok = flag == 1 and np.all(np.isfinite(x))
            rec("daqp.solve (fresh, hot sense)", time.thread_time() - t0, ok, x[0])
            # proxsuite dense: box constraints for the variable bounds
            lb, ub = d.bl[:n], d.bu[:n]
            t0 = time.thread_time()
            if first:
                pxs.init(d.h, q, None, None, d.ag, d.bl[n:], d.bu[n:], lb, ub)
            else:
                pxs.update(H=d.h, g=q, C=d.ag, l=d.bl[n:], u=d.bu[n:], l_box=lb, u_box=ub)
            pxs.solve()
            ok = pxs.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
            rec("proxsuite dense", time.thread_time() - t0, ok and np.all(np.isfinite(pxs.results.x)),
                pxs.results.x[0])
            # PIQP dense
            hf = np.asfortranarray(d.h)
            gf = np.asfortranarray(d.ag)
            ubx = np.minimum(ub, 1e30)
            t0 = time.thread_time()
            if first:
                pq.setup(hf, q, None, None, gf, d.bl[n:], d.bu[n:], lb, ubx)
            else:
                pq.update(P=hf, c=q, G=gf, h_l=d.bl[n:], h_u=d.bu[n:], x_l=lb, x_u=ubx)
            st = pq.solve()
            ok = st == piqp.PIQP_SOLVED and np.all(np.isfinite(pq.result.x))
            rec("piqp dense", time.thread_time() - t0, ok, pq.result.x[0])
            ref = reference(mpc, (px, q, ax, lv, uv), dq.x)
            rec("reference", 0.0, ref is not None, ref if ref is not None else np.nan)
            first = False
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["pltv_mpc", "pltv_mpc_paper"])
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--every", type=int, default=1000, help="a capture window starts every N periods")
    ap.add_argument("--window", type=int, default=200, help="consecutive QPs per window (= --every: all)")
    ap.add_argument("--seconds", type=float, default=None, help="simulated seconds (default: the scenario's)")
    ap.add_argument("--loop-solver", default="osqp", help="solver of the closed loop that produces the QPs")
    args = ap.parse_args()
    simulate("step_slew", with_solver("pltv_mpc", args.loop_solver), duration_s=0.2)   # JIT warm-up
    rows = []
    for config in args.configs:
        for scen in args.scenarios:
            cap = capture(scen, config, args.loop_solver, args.every, args.window, args.seconds)
            for axis, st in cap.items():
                res = run_solvers(st["mpc"], st["windows"])
                ref = np.asarray(res.pop("reference")["du0"])
                p = st["mpc"].params
                for name, r in res.items():
                    t = np.asarray(r["t"]) * 1e6
                    err = np.abs(np.asarray(r["du0"]) - ref)
                    err = err[np.isfinite(err)]
                    rows.append((config, scen, axis, f"{p.Np}/{p.Nc}", name, t.size, np.median(t),
                                 np.percentile(t, 99), r["fail"], err.max() if err.size else float("nan"),
                                 int(np.sum(~np.isfinite(ref)))))
    load = os.getloadavg()[0]
    print(f"QPs captured: {args.window} consecutive every {args.every} periods; loop solver "
          f"{args.loop_solver}; load average (1 min) {load:.2f} on {os.cpu_count()} cores\n")
    print("| config | scenario | axis | Np/Nc | solver | QPs | median us | p99 us | failures "
          "| max abs(du0 - ref) mA | QPs without reference |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} | {r[5]} | {r[6]:.1f} | {r[7]:.1f} | {r[8]} "
              f"| {r[9]:.1e} | {r[10]} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
