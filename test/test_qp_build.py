"""The condensed QP of the LTV-MPC (SPEC 4.2) and its solver backends (qp_backends.py).

1. The production build (numba ``build_qp``, OSQP form) equals a QP built independently here
   with dense numpy from the same linearisation (Ad, Bd, Gd, d_e of the kernels): prediction
   matrices from matrix powers, the cost from its definition, every constraint row, for several
   horizons including Nc = 1 and Nc = Np, on both axes.
2. Every backend returns the same du_0 on QPs recorded from a closed loop, within a tolerance
   derived from the solver's stopping rule.
3. An injected non-finite QP and an injected infeasible QP are never applied by either backend:
   the fallback (shifted plan, else hold) is taken and counted.
"""
from __future__ import annotations

import numpy as np
import pytest
from drillarm_control import kernels as K
from drillarm_control.configs import config_from_parameters, flatten_axis, load_config, make_controller
from drillarm_control.ltv_mpc import _SLACK_SCALE, LTVMPC, MPCParams
from drillarm_control.model import build_model
from drillarm_control.qp_backends import DAQP_OUT_FLAG, SOLVERS, DaqpBackend, OsqpBackend, scatter_dense
from drillarm_sim.simulate import simulate

TS = 1e-3
RNG = np.random.default_rng(7)


def _operating_point(axis: str):
    """A moving state inside the stroke, chamber pressures near the middle, some disturbance."""
    model = build_model(axis)
    y_mid = 0.5 * (model.y_min + model.y_max)
    x0 = np.array([y_mid, 0.02 if axis == "slew" else 0.005, 0.3 if axis == "slew" else 0.05])
    return model, x0, 1.3, 0.004, 4.0e6, 3.0e6


def _dense_qp(model, pr: MPCParams, fric: bool, x0, z4, u_prev, p1, p2, w, ref):
    """The condensed QP of SPEC 4.2 in dense numpy, in OSQP's form (1/2 x'Px + q'x, l <= Ax <= u).

    x = [du_0..du_{Nc-1} in mA, s] with eps = _SLACK_SCALE s. Objective = J / 2 with
    J = Q sum_i (y_i - r_i)^2 + R sum du_i^2 + S sum u_i^2 + rho eps^2 (u, du in mA).
    """
    np_, nc = pr.Np, pr.Nc
    pv = model.pv
    dist0 = z4 + w[0]
    ac, bc = K.jacobian(pv, x0, u_prev, p1, p2, dist0, fric)
    bg = np.zeros((3, 2))
    bg[:, 0] = bc
    bg[2, 1] = 1.0
    ad, bgd = K.zoh(ac, bg, TS)
    bd, gd = bgd[:, 0], bgd[:, 1]
    de = K.rk4_step(pv, x0, u_prev, p1, p2, dist0, fric, TS, pr.nsub) - ad @ x0 - bd * u_prev
    c = np.array([1.0, 0.0, 0.0])
    powers = [np.linalg.matrix_power(ad, k) for k in range(np_ + 1)]
    # y_{i+1} = C x_{i+1}; x_{i+1} = Ad^{i+1} x0 + sum_{l<=i} Ad^{i-l} (Bd u_l + de + Gd (w_l - w_0))
    yfree = np.array([c @ (powers[i + 1] @ x0 + sum(powers[i - l] @ (bd * u_prev + de + gd * (w[l] - w[0]))
                                                     for l in range(i + 1))) for i in range(np_)])
    # u_l = u_prev + 1e-3 sum_{j <= min(l, Nc-1)} du_j  ->  dy_{i+1}/d du_j = 1e-3 C sum_{l=j..i} Ad^{i-l} Bd
    tm = np.zeros((np_, nc))
    for i in range(np_):
        for j in range(min(i, nc - 1) + 1):
            tm[i, j] = 1e-3 * sum(c @ powers[i - l] @ bd for l in range(j, i + 1))
    lmat = np.tril(np.ones((nc, nc)))          # u_i (mA) = u_prev + L dU
    e = yfree - ref[1:np_ + 1]
    up_ma = u_prev * 1e3
    n = nc + 1
    p = np.zeros((n, n))
    p[:nc, :nc] = pr.Q * tm.T @ tm + pr.R * np.eye(nc) + pr.S * lmat.T @ lmat
    p[nc, nc] = pr.rho * _SLACK_SCALE ** 2
    q = np.zeros(n)
    q[:nc] = pr.Q * tm.T @ e + pr.S * up_ma * lmat.T @ np.ones(nc)
    big = 1e30
    rows, lo, hi = [], [], []
    for j in range(nc):                                        # |du_j| <= du_max
        r = np.zeros(n)
        r[j] = 1.0
        rows.append(r)
        lo.append(-pr.du_max * 1e3)
        hi.append(pr.du_max * 1e3)
    for j in range(nc):                                        # |u_j| <= u_max
        rows.append(np.concatenate([lmat[j], [0.0]]))
        lo.append(-pr.u_max * 1e3 - up_ma)
        hi.append(pr.u_max * 1e3 - up_ma)
    for i in range(np_):                                       # y_i - eps <= y_max
        rows.append(np.concatenate([tm[i], [-_SLACK_SCALE]]))
        lo.append(-big)
        hi.append(pr.y_max - yfree[i])
    for i in range(np_):                                       # y_i + eps >= y_min
        rows.append(np.concatenate([tm[i], [_SLACK_SCALE]]))
        lo.append(pr.y_min - yfree[i])
        hi.append(big)
    r = np.zeros(n)                                            # eps >= 0
    r[nc] = 1.0
    rows.append(r)
    lo.append(0.0)
    hi.append(big)
    return {"P": p, "q": q, "A": np.array(rows), "l": np.array(lo), "u": np.array(hi), "T": tm,
            "yfree": yfree, "e": e, "L": lmat}


@pytest.mark.parametrize("axis", ["slew", "pitch"])
@pytest.mark.parametrize("np_, nc", [(10, 1), (8, 8), (19, 13), (15, 13), (6, 3), (1, 1)])
@pytest.mark.parametrize("fric", [False, True])
def test_production_qp_equals_the_dense_numpy_build(axis, np_, nc, fric):
    model, x0, z4, u_prev, p1, p2 = _operating_point(axis)
    pr = MPCParams(Np=np_, Nc=nc, Q=2.1e13, R=5e5, S=1192.0, u_max=0.0185, y_min=model.y_min,
                   y_max=model.y_max)
    w = 0.05 * RNG.standard_normal(np_)
    ref = x0[0] + 1e-3 * np.cumsum(np.ones(np_ + 1))
    mpc = LTVMPC(model, pr, TS, friction_at_state=fric)
    got = {}
    mpc.qp_hook = lambda m: got.update(m.qp_arrays())
    mpc.solve(x0, z4, u_prev, p1, p2, w, ref)
    want = _dense_qp(model, pr, fric, x0, z4, u_prev, p1, p2, w, ref)
    # different summation orders (recursion vs matrix powers): agreement to ~1e-12 relative
    for key in ("P", "q", "A"):
        scale = np.abs(want[key]).max()
        np.testing.assert_allclose(got[key], want[key], rtol=1e-9, atol=1e-11 * scale, err_msg=key)
    for key in ("l", "u"):
        np.testing.assert_allclose(got[key], want[key], rtol=1e-9, atol=1e-12, err_msg=key)
    # the dense cost really is J / 2 + const: check the definition at random points
    t, e, lmat = want["T"], want["e"], want["L"]

    def half_j(x):
        du, eps = x[:nc], _SLACK_SCALE * x[nc]
        u = u_prev * 1e3 + lmat @ du
        return 0.5 * (pr.Q * np.sum((e + t @ du) ** 2) + pr.R * du @ du + pr.S * u @ u + pr.rho * eps ** 2)

    base = half_j(np.zeros(nc + 1))
    for _ in range(3):
        x = RNG.standard_normal(nc + 1)
        quad = 0.5 * x @ got["P"] @ x + got["q"] @ x
        assert quad == pytest.approx(half_j(x) - base, rel=1e-7, abs=1e-9 * abs(base))


# --- backends on recorded QPs ----------------------------------------------------------------------
def _record(config: str, scenario: str, axis: str, seconds: float):
    """QPs (OSQP-form work vectors) built along a closed loop of the shipped configuration."""
    ctrls = {axis: make_controller(axis, config)}
    mpc = ctrls[axis].mpc
    qps = []
    mpc.qp_hook = lambda m: qps.append(tuple(a.copy() for a in (m._px, m._q, m._ax, m._l, m._u)))
    simulate(scenario, config, duration_s=seconds, controllers=ctrls, axes=(axis,))
    return mpc, qps


def _dense(mpc, px, ax):
    """Dense P (symmetric) and A of recorded CSC values (the MPC's fixed pattern)."""
    import scipy.sparse as sp
    p_rows, p_ptr, a_rows, a_ptr = mpc._pat
    n, m = mpc.n_var, mpc.n_con
    pu = sp.csc_matrix((px, p_rows, p_ptr), shape=(n, n)).toarray()
    return pu + np.triu(pu, 1).T, sp.csc_matrix((ax, a_rows, a_ptr), shape=(m, n)).toarray()


def _kkt_solution(p, a, q, lv, uv, active):
    """Exact solution of the QP for a given active set (numpy, null-space method), to compare against.

    x = x_p + Z y with A_act x_p = b and Z spanning the null space of A_act; y minimises the cost
    on that affine set: (Z'PZ) y = -Z'(P x_p + q). Well conditioned even though P (~1e9..1e13)
    and the unit constraint rows differ by many decades (the full KKT matrix does not solve).
    """
    import scipy.linalg
    act = np.flatnonzero(active)
    if act.size == 0:
        return np.linalg.solve(p, -q)
    a_act = a[act]
    b = np.where(active[act] > 0, uv[act], lv[act])
    x_p = np.linalg.lstsq(a_act, b, rcond=None)[0]
    z = scipy.linalg.null_space(a_act)
    if z.shape[1] == 0:
        return x_p
    y = np.linalg.solve(z.T @ p @ z, -z.T @ (p @ x_p + q))
    return x_p + z @ y


@pytest.mark.parametrize("config, scenario, axis", [("pltv_mpc", "step_slew", "slew"),
                                                    ("pltv_mpc", "step_pitch", "pitch"),
                                                    ("pltv_mpc_paper", "step_slew", "slew")])
def test_backends_agree_on_recorded_qps(config, scenario, axis):
    mpc, qps = _record(config, scenario, axis, 1.0)
    assert len(qps) > 100
    pr = mpc.params
    n, m = mpc.n_var, mpc.n_con
    dq = DaqpBackend(mpc._pat, n, m, pr)
    osq = OsqpBackend(mpc._pat, n, m, pr)
    warm = np.zeros(n)
    n_active = osqp_failed = 0
    for px, q, ax, lv, uv in qps:
        # the QPs are strictly convex and feasible (slack on the output limits): an active-set
        # method ends at the optimum every time
        assert dq.solve(px, q, ax, lv, uv, warm), dq.status
        osqp_ok = osq.solve(px, q, ax, lv, uv, warm)
        osqp_failed += not osqp_ok      # e.g. 'solved inaccurate': the MPC's fallback, not compared
        if osqp_ok:
            warm[: pr.Nc - 1] = osq.x[1:pr.Nc]
        # DAQP is an active-set method: its x solves the KKT system of its active set exactly
        # (to rounding, cond(P) * 1e-16); recover the set from the constraint values it touches.
        p, amat = _dense(mpc, px, ax)
        v = amat @ dq.x
        span = 1e-9 * (1.0 + np.abs(v))
        active = np.where(uv - v <= span, 1, np.where(v - lv <= span, -1, 0))
        x_ref = _kkt_solution(p, amat, q, lv, uv, active)
        n_active += int(np.any(active[:2 * pr.Nc] != 0))
        cond = np.linalg.cond(p)
        assert np.all(amat @ x_ref <= uv + 1e-9 * (1 + np.abs(uv))), "reference active set is wrong"
        assert abs(dq.x[0] - x_ref[0]) <= 1e-14 * cond * (1.0 + abs(x_ref[0]))
        # OSQP stops when the dual residual |Px + q + A'y| <= eps_abs + eps_rel * max(|Px|, |A'y|, |q|)
        # (and the primal one likewise): the distance to the optimum is bounded by that residual over
        # the smallest eigenvalue of P, plus the primal tolerance in the variables' units (mA).
        lam_min = np.linalg.eigvalsh(p)[0]
        grad_scale = max(np.abs(p @ x_ref).max(), np.abs(q).max())
        bound = ((pr.eps_abs + pr.eps_rel * grad_scale) / lam_min
                 + pr.eps_abs + pr.eps_rel * np.abs(x_ref).max())
        # OSQP tests its criteria on the scaled problem (Ruiz scaling, 10 passes): allow a factor 10
        if osqp_ok:
            assert abs(osq.x[0] - x_ref[0]) <= 10 * bound, (osq.x[0], x_ref[0], bound)
    assert osqp_failed <= 0.02 * len(qps)
    assert n_active > 0          # the recorded loop did hit the rate or current limits


@pytest.mark.parametrize("config, scenario, axis", [("pltv_mpc", "step_slew", "slew"),
                                                    ("pltv_mpc", "step_pitch", "pitch")])
def test_daqp_c_api_equals_the_daqp_python_model_bit_for_bit(config, scenario, axis):
    """The backend calls DAQP's C functions in the order daqp.Model does (drillarm_control.daqp_c), so
    on the same QPs, in the same sequence, every solution, flag and iteration count is Model's exactly."""
    import daqp

    mpc, qps = _record(config, scenario, axis, 1.0)
    assert len(qps) > 100
    pr = mpc.params
    n, m = mpc.n_var, mpc.n_con
    dq = DaqpBackend(mpc._pat, n, m, pr)
    ref = DaqpBackend(mpc._pat, n, m, pr)     # only its dense buffers and settings: Model solves them
    model = None
    iters = []
    for px, q, ax, lv, uv in qps:
        ok = dq.solve(px, q, ax, lv, uv, None)
        scatter_dense(ref.p_rows, ref.p_ptr, ref.a_rows, ref.a_ptr, px, ax, lv, uv,
                      ref.h, ref.ag, ref.bu, ref.bl)
        ref.f[:] = q
        ref.sense[:] = 0
        if model is None:
            model = daqp.Model()
            model.settings = ref._settings()
            assert model.setup(ref.h, ref.f, ref.ag, ref.bu, ref.bl, ref.sense)[0] >= 0
        else:
            model.update(H=ref.h, f=ref.f, A=ref.ag, bupper=ref.bu, blower=ref.bl, sense=ref.sense)
        x, _fval, flag, info = model.solve()
        assert ok == (flag == 1)
        assert (int(dq.out[DAQP_OUT_FLAG]), dq.iterations) == (flag, info["iterations"])
        assert np.array_equal(dq._xs, x), (dq._xs, x)
        iters.append(info["iterations"])
    assert max(iters) > 1          # not only trivial QPs: some needed constraints added


@pytest.mark.parametrize("config, scenario, axis", [("pltv_mpc", "step_slew", "slew"),
                                                    ("pltv_mpc_paper", "step_pitch", "pitch")])
def test_compiled_period_equals_the_stepwise_period(config, scenario, axis):
    """The DAQP period in one compiled call (ltv_mpc.mpc_period) and in steps (build, backend, plan:
    the path of the first solve, of OSQP and of a qp_hook) give the same commands and diagnostics,
    bit for bit, along a closed loop."""
    runs = {}
    for path in ("compiled", "stepwise"):
        ctl = make_controller(axis, config)
        if path == "stepwise":
            ctl.mpc.qp_hook = lambda m: None          # any hook takes the stepwise path
        seen = []
        orig = ctl.step

        def step(*a, _orig=orig, _ctl=ctl, _seen=seen):
            i = _orig(*a)
            d, li = _ctl.diagnostics, _ctl.mpc.last_info
            _seen.append((i, d.qp_status, d.iterations, d.fallbacks, d.holding, d.u_effective_A, tuple(d.z),
                          li["fallback"], li["predicted_y1"]))
            return i
        ctl.step = step
        simulate(scenario, config, duration_s=1.0, controllers={axis: ctl}, axes=(axis,))
        runs[path] = seen
    assert len(runs["compiled"]) == 1000
    assert sum(r[1] == "solved" for r in runs["compiled"]) > 100
    assert runs["compiled"] == runs["stepwise"]


def test_daqp_struct_layouts_read_what_daqp_model_reads():
    """The declared structs (daqp_c) against the wheel's own Cython view of them: every settings field
    read through our DAQPSettings equals daqp.Model's, and DAQPResult's exitflag, iterations and fval
    read through our struct equal what Model returns for the same QP. A workspace whose sizes read back
    wrong is refused."""
    import daqp
    from drillarm_control import daqp_c

    pr = MPCParams(Np=6, Nc=3)
    mpc = LTVMPC(build_model("slew"), pr, TS)
    be = mpc.backend
    mpc.solve(np.zeros(3), 0.0, 0.0, 3.5e6, 3.5e6, np.zeros(pr.Np), np.full(pr.Np + 1, 0.01))
    ws = be._ws
    assert ws.ready and mpc.last_info["qp_status"] == "solved"
    model = daqp.Model()
    model.settings = be._settings()
    want = model.settings
    ours = ws._work.settings.contents
    assert {k: getattr(ours, k) for k in want} == want
    # the same QP through Model: flag, iterations and objective as our Result struct holds them
    assert model.setup(be.h, be.f, be.ag, be.bu, be.bl, np.zeros_like(be.sense))[0] >= 0
    x, fval, flag, info = model.solve()
    be.sense[:] = 0                                       # cold, as every period (the LDP is this QP's)
    assert ws.update() >= 0
    res = ws.solve()
    assert (res.exitflag, res.iter, res.fval) == (flag, info["iterations"], fval)
    assert np.array_equal(be._xs, x)
    ws.check_layout()
    ws.m += 1                                             # what a different struct layout would read
    with pytest.raises(RuntimeError, match="layout mismatch"):
        ws.check_layout()
    ws.m -= 1
    assert daqp_c.UPDATE_ALL == 31


# --- injected bad QPs are never applied ---------------------------------------------------------------
def _loop_until_plan(solver: str):
    pr = MPCParams(Np=12, Nc=6, solver=solver)
    model = build_model("slew")
    mpc = LTVMPC(model, pr, TS)
    x = np.array([0.5, 0.0, 0.0])
    w = np.zeros(pr.Np)
    ref = np.full(pr.Np + 1, 0.52)
    u = 0.0
    du = mpc.solve(x, 0.0, u, 3.5e6, 3.5e6, w, ref)
    assert mpc.last_info["fallback"] is None and du != 0.0
    return mpc, x, u + du, w, ref


def _inject_nan(m):
    m._q[0] = np.nan


def _inject_infeasible(m):
    # u_0 = u_prev + du_0 pinned far beyond what one increment (|du_0| <= du_max) can reach
    nc = m.params.Nc
    reach = (m.params.du_max * 1e3) * 10
    m._l[nc] = m._u[nc] = reach


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("inject, status", [(_inject_nan, "invalid_qp"), (_inject_infeasible, None)])
def test_injected_bad_qp_is_never_applied(solver, inject, status):
    mpc, x, u, w, ref = _loop_until_plan(solver)
    plan = mpc.plan.copy()
    before = mpc.fallbacks
    mpc.qp_hook = inject
    du = mpc.solve(x, 0.0, u, 3.5e6, 3.5e6, w, ref)
    li = mpc.last_info
    assert mpc.fallbacks == before + 1
    assert li["fallback"] == "shifted_plan"
    assert du == pytest.approx(plan[1], abs=0.0)     # the next move of the accepted plan, not the bad QP's
    if status is not None:
        assert li["qp_status"] == status
    else:
        assert li["qp_status"] != "solved"
    # a run of failures walks down the old plan, then holds u (du = 0); a good QP is accepted again
    for _ in range(mpc.params.Nc):
        du = mpc.solve(x, 0.0, u, 3.5e6, 3.5e6, w, ref)
    assert li["fallback"] == "hold" and du == 0.0
    mpc.qp_hook = None
    mpc.solve(x, 0.0, u, 3.5e6, 3.5e6, w, ref)
    assert li["fallback"] is None and li["qp_status"] == "solved"


# --- the setting ------------------------------------------------------------------------------------
def test_solver_setting_is_validated_and_declared():
    cfg = load_config("pltv_mpc")
    flat = flatten_axis(cfg, "slew")
    assert flat["slew.mpc.solver"] == SOLVERS[0]
    for s in SOLVERS:
        ok = config_from_parameters({**flat, "slew.mpc.solver": s}, "eso_mpc")
        assert ok.axis("slew").get("mpc").solver == s
    with pytest.raises(ValueError, match="solver must be one of"):
        config_from_parameters({**flat, "slew.mpc.solver": "cplex"}, "eso_mpc")
    with pytest.raises(ValueError, match="string"):
        config_from_parameters({**flat, "slew.mpc.solver": 3}, "eso_mpc")
