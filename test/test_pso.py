"""PSO engine and AHP (SPEC 4.3): optimisation, constraints, determinism, checkpoint/resume, backends."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from drillarm_sim.ahp import RANDOM_INDEX, ahp_weights, objective_weights
from drillarm_sim.pso import (
    DaskBackend,
    Param,
    ParamSpace,
    ProcessBackend,
    PSOOptions,
    SerialBackend,
    SlowObjective,
    rosenbrock,
    run_pso,
    save_convergence_plot,
    sphere,
)


def _same(a, b) -> None:
    """Two PSO results are identical: best, every evaluated particle and cost, history costs."""
    assert a.best_params == b.best_params
    assert a.best_cost == b.best_cost
    np.testing.assert_array_equal(a.evaluated_x, b.evaluated_x)
    np.testing.assert_array_equal(a.evaluated_costs, b.evaluated_costs)
    assert [h["best_cost"] for h in a.history] == [h["best_cost"] for h in b.history]


MPC_LIKE = ParamSpace([
    Param("Np", 5, 20, "int"),
    Param("Nc", 2, 15, "int", upper="Np"),
    Param("Q", 2e10, 2e15, "log"),
    Param("R", 5e3, 5e5, "log"),
    Param("S", 500, 1500),
])


def _pushes_nc_up(params) -> float:
    # Optimum wants Nc as large and Np as small as possible: presses on the Nc <= Np bound.
    return float(params["Np"] - 2.0 * params["Nc"] + abs(np.log10(params["Q"]) - 12.3))


# ---------------------------------------------------------------------------- optimisation
def test_sphere_minimum_found():
    space = ParamSpace([Param(n, -5.0, 5.0) for n in "abcd"])
    res = run_pso(sphere, space, PSOOptions(swarm_size=30, iterations=80), seed=3, progress=False)
    assert res.complete and res.iterations_done == 80
    assert res.best_cost < 1e-4
    assert all(abs(v) < 1e-2 for v in res.best_params.values())
    # the global best never gets worse and improves on the initial swarm by orders of magnitude
    costs = res.best_costs()
    assert np.all(np.diff(costs) <= 0.0)
    assert costs[-1] < 1e-3 * costs[0]


def test_rosenbrock_integer_minimum_exact():
    space = ParamSpace([Param("x", -20, 20, "int"), Param("y", -20, 20, "int")])
    res = run_pso(rosenbrock, space, PSOOptions(swarm_size=20, iterations=40), seed=0, progress=False)
    assert res.best_params == {"x": 1, "y": 1}
    assert res.best_cost == 0.0
    assert all(isinstance(v, int) for v in res.best_params.values())


def test_rosenbrock_continuous_valley():
    space = ParamSpace([Param("x", -2.0, 2.0), Param("y", -1.0, 3.0)])
    res = run_pso(rosenbrock, space, PSOOptions(swarm_size=30, iterations=150), seed=1, progress=False)
    assert abs(res.best_params["x"] - 1.0) < 0.02 and abs(res.best_params["y"] - 1.0) < 0.04


def test_initial_point_is_evaluated_and_bounds_the_result():
    space = ParamSpace([Param("x", -20, 20, "int"), Param("y", -20, 20, "int")])
    res = run_pso(rosenbrock, space, PSOOptions(swarm_size=5, iterations=1), seed=0, progress=False,
                  initial_points=[{"x": 1, "y": 1}])
    assert res.evaluated_params()[0] == {"x": 1, "y": 1}
    assert res.best_cost == 0.0


# ---------------------------------------------------------------------------- param space
def test_decode_encode_roundtrip_and_equal_integer_bins():
    for values in ({"Np": 10, "Nc": 3, "Q": 2e12, "R": 8e4, "S": 1100.0},
                   {"Np": 5, "Nc": 5, "Q": 2e10, "R": 5e5, "S": 500.0},
                   {"Np": 20, "Nc": 15, "Q": 2e15, "R": 5e3, "S": 1500.0}):
        back = MPC_LIKE.decode(MPC_LIKE.encode(values))
        assert back["Np"] == values["Np"] and back["Nc"] == values["Nc"]
        for k in ("Q", "R", "S"):
            assert back[k] == pytest.approx(values[k], rel=1e-12)
    # uniform unit coordinates give every Np value the same share (16 values in 5..20)
    xs = np.random.default_rng(0).random((16000, MPC_LIKE.dim))
    nps = np.array([MPC_LIKE.decode(x)["Np"] for x in xs])
    counts = np.bincount(nps, minlength=21)[5:21]
    assert counts.min() > 0.85 * 1000 and counts.max() < 1.15 * 1000


def test_bad_space_and_values_rejected():
    with pytest.raises(ValueError, match="earlier int"):
        ParamSpace([Param("Nc", 2, 15, "int", upper="Np"), Param("Np", 5, 20, "int")])
    with pytest.raises(ValueError, match="lo > 0"):
        Param("Q", 0.0, 1.0, "log")
    with pytest.raises(ValueError, match="not an integer"):
        MPC_LIKE.encode({"Np": 6, "Nc": 7, "Q": 2e12, "R": 8e4, "S": 1100.0})  # Nc > Np
    with pytest.raises(ValueError, match="outside"):
        MPC_LIKE.encode({"Np": 6, "Nc": 3, "Q": 2e9, "R": 8e4, "S": 1100.0})


def test_constraints_hold_for_every_particle_ever_evaluated():
    res = run_pso(_pushes_nc_up, MPC_LIKE, PSOOptions(swarm_size=25, iterations=30), seed=5, progress=False)
    evaluated = res.evaluated_params()
    assert len(evaluated) == 25 * 30
    for p in evaluated:
        assert isinstance(p["Np"], int) and isinstance(p["Nc"], int)
        assert 5 <= p["Np"] <= 20 and 2 <= p["Nc"] <= min(15, p["Np"])
        assert 2e10 * (1 - 1e-12) <= p["Q"] <= 2e15 * (1 + 1e-12)
        assert 5e3 * (1 - 1e-12) <= p["R"] <= 5e5 * (1 + 1e-12)
        assert 500.0 <= p["S"] <= 1500.0
    assert np.all((res.evaluated_x >= 0.0) & (res.evaluated_x <= 1.0))
    # the swarm found the constrained corner Nc == Np (as small a gap as the objective wants)
    assert res.best_params["Nc"] == res.best_params["Np"]


def test_nan_and_inf_costs_get_the_finite_penalty():
    def f(p):
        return float("nan") if p["a"] > 0.0 else (float("inf") if p["a"] < -4.0 else p["a"] ** 2)

    opts = PSOOptions(swarm_size=10, iterations=5, penalty=123.0)
    res = run_pso(f, ParamSpace([Param("a", -5.0, 5.0)]), opts, seed=0, progress=False)
    assert np.all(np.isfinite(res.evaluated_costs))
    assert np.any(res.evaluated_costs == 123.0)
    assert res.best_cost < 123.0 and res.best_params["a"] <= 0.0


# ---------------------------------------------------------------------------- determinism, resume
def test_same_seed_same_result_other_seed_differs():
    opts = PSOOptions(swarm_size=12, iterations=10)
    a = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=11, progress=False)
    b = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=11, progress=False)
    c = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=12, progress=False)
    _same(a, b)
    assert not np.array_equal(a.evaluated_x, c.evaluated_x)


def test_resume_after_stop_equals_uninterrupted(tmp_path):
    opts = PSOOptions(swarm_size=8, iterations=12)
    full = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=2, progress=False)
    ck = tmp_path / "ck.json"
    part = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=2, progress=False, checkpoint=ck, max_iterations=5)
    assert not part.complete and part.iterations_done == 5
    assert json.loads(ck.read_text())["iteration"] == 5
    part2 = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=2, progress=False, checkpoint=ck, resume=True,
                    max_iterations=3)
    assert part2.iterations_done == 8
    rest = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=2, progress=False, checkpoint=ck, resume=True)
    assert rest.complete
    _same(full, rest)
    # resuming a finished run does no evaluation and returns the same result
    again = run_pso(lambda p: pytest.fail("must not evaluate"), MPC_LIKE, opts, seed=2, progress=False,
                    checkpoint=ck, resume=True)
    _same(full, again)


def test_resume_refuses_a_checkpoint_of_other_settings(tmp_path):
    ck = tmp_path / "ck.json"
    run_pso(sphere, MPC_LIKE, PSOOptions(swarm_size=4, iterations=3), seed=0, progress=False,
            checkpoint=ck, max_iterations=1)
    with pytest.raises(ValueError, match="seed"):
        run_pso(sphere, MPC_LIKE, PSOOptions(swarm_size=4, iterations=3), seed=1, progress=False,
                checkpoint=ck, resume=True)
    with pytest.raises(ValueError, match="options"):
        run_pso(sphere, MPC_LIKE, PSOOptions(swarm_size=5, iterations=3), seed=0, progress=False,
                checkpoint=ck, resume=True)
    ck.write_text("{}")
    with pytest.raises(ValueError, match="not a drillarm PSO checkpoint"):
        run_pso(sphere, MPC_LIKE, PSOOptions(swarm_size=4, iterations=3), seed=0, progress=False,
                checkpoint=ck, resume=True)


_KILL_SCRIPT = textwrap.dedent("""
    import sys
    from drillarm_sim.pso import Param, ParamSpace, PSOOptions, SlowObjective, run_pso
    space = ParamSpace([Param("x", -3.0, 3.0), Param("y", -3.0, 3.0), Param("n", 1, 9, "int")])
    run_pso(SlowObjective("sphere", float(sys.argv[2])), space, PSOOptions(swarm_size=6, iterations=15),
            seed=7, checkpoint=sys.argv[1], resume=True, progress=False)
""")


def test_sigkill_mid_run_then_resume_equals_uninterrupted(tmp_path):
    space = ParamSpace([Param("x", -3.0, 3.0), Param("y", -3.0, 3.0), Param("n", 1, 9, "int")])
    opts = PSOOptions(swarm_size=6, iterations=15)
    ck = tmp_path / "ck.json"
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), str(ck), "0.02"])
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            if ck.exists() and json.loads(ck.read_text())["iteration"] >= 3:
                break
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    killed_at = json.loads(ck.read_text())["iteration"]  # the file is whole: written atomically
    assert 3 <= killed_at < 15
    rest = run_pso(SlowObjective("sphere"), space, opts, seed=7, checkpoint=ck, resume=True, progress=False)
    full = run_pso(SlowObjective("sphere"), space, opts, seed=7, progress=False)
    _same(full, rest)
    assert not list(tmp_path.glob(".ck.json.*.tmp"))


class _TermwiseSphere:
    """sum of x_i^2, accumulated term by term; with a bound it stops once the sum exceeds it."""

    supports_bound = True

    def __init__(self):
        self.terms_evaluated = 0

    def __call__(self, params, bound=None):
        total = 0.0
        for v in params.values():
            total += float(v) ** 2
            self.terms_evaluated += 1
            if bound is not None and total > bound:
                return total
        return total


def test_early_stop_with_personal_best_bound_keeps_the_trajectory():
    space = ParamSpace([Param(n, -5.0, 5.0) for n in "abcdef"])
    opts = PSOOptions(swarm_size=10, iterations=15)
    full_obj, bounded_obj = _TermwiseSphere(), _TermwiseSphere()
    full = run_pso(full_obj, space, opts, seed=4, progress=False, early_stop=False)
    fast = run_pso(bounded_obj, space, opts, seed=4, progress=False, early_stop=True)
    np.testing.assert_array_equal(full.evaluated_x, fast.evaluated_x)
    assert full.best_params == fast.best_params and full.best_cost == fast.best_cost
    assert np.all(fast.evaluated_costs <= full.evaluated_costs)  # early stops are lower bounds
    assert bounded_obj.terms_evaluated < full_obj.terms_evaluated


# ---------------------------------------------------------------------------- backends
def test_process_and_dask_backends_match_serial():
    from distributed import Client, LocalCluster

    opts = PSOOptions(swarm_size=7, iterations=4)
    ref = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=9, backend=SerialBackend(), progress=False)
    with ProcessBackend(workers=2) as pb:
        by_proc = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=9, backend=pb, progress=False)
    _same(ref, by_proc)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        by_dask = run_pso(_pushes_nc_up, MPC_LIKE, opts, seed=9, backend=DaskBackend(client=client),
                          progress=False)
    _same(ref, by_dask)




def test_convergence_plot_written(tmp_path):
    res = run_pso(sphere, ParamSpace([Param("a", -1.0, 1.0)]), PSOOptions(swarm_size=4, iterations=3),
                  seed=0, progress=False)
    out = tmp_path / "conv.png"
    save_convergence_plot(res, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------- AHP
def test_ahp_consistent_matrix_exact_weights():
    # a_ij = w_i / w_j with w = (4, 2, 1)/7 is perfectly consistent: lambda_max = n, CI = CR = 0
    res = ahp_weights([[1, 2, 4], [1 / 2, 1, 2], [1 / 4, 1 / 2, 1]])
    np.testing.assert_allclose(res.weights, [4 / 7, 2 / 7, 1 / 7], rtol=1e-12)
    assert res.lambda_max == pytest.approx(3.0, abs=1e-12)
    assert res.ci == pytest.approx(0.0, abs=1e-12) and res.cr == pytest.approx(0.0, abs=1e-12)


def test_ahp_cr_definition_and_rejection():
    m = np.array([[1, 3, 5], [1 / 3, 1, 3], [1 / 5, 1 / 3, 1]])
    res = ahp_weights(m)
    lam = max(np.linalg.eigvals(m).real)
    assert res.ci == pytest.approx((lam - 3) / 2) and res.cr == pytest.approx(res.ci / RANDOM_INDEX[3])
    assert RANDOM_INDEX[3] == 0.58
    with pytest.raises(ValueError, match="inconsistent"):
        ahp_weights([[1, 9, 1 / 9], [1 / 9, 1, 9], [9, 1 / 9, 1]])  # a cycle of preferences
    with pytest.raises(ValueError, match="reciprocal"):
        ahp_weights([[1, 2, 3], [2, 1, 1], [1 / 3, 1, 1]])
    with pytest.raises(ValueError, match="square"):
        ahp_weights([[1, 2]])


def test_project_objective_weights_follow_the_priority():
    res = objective_weights()
    w = res.as_dict()
    assert w["tracking"] > w["steady_state"] > w["actuator"] > 0.0
    assert sum(res.weights) == pytest.approx(1.0)
    assert res.cr < 0.1
