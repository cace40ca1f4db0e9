"""PSO tuning on the real closed loop (SPEC 4.3, 4.4): objective, CLI, outputs, backends, shipped sets.

The objective is the sum over the tuning cases of each axis (the step test, the small-signal
precision case and that case on the field plant, objective.TUNING_CASES), each normalised by the
untuned ltv_mpc on its own case."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from drillarm_control.configs import (
    config_from_parameters,
    flatten_axis,
    list_configs,
    load_config,
    make_controller,
)
from drillarm_sim.ahp import objective_weights
from drillarm_sim.objective import (
    FINAL_ERROR_FLOOR,
    TUNING_CASES,
    TUNING_SCENARIO,
    CaseSumObjective,
    ClosedLoopObjective,
    make_objective,
    mpc_space,
    run_axis,
    with_params,
)
from drillarm_sim.pso import DaskBackend, ProcessBackend, PSOOptions, run_pso
from drillarm_sim.simulate import simulate
from drillarm_sim.tune import main as tune_main

# the controller's OSQP wrapper warns once per setup about a future default; not ours to fix here
pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")]

PAPER_OPTIMUM = {"Np": 10, "Nc": 3, "Q": 2e12, "R": 8e4, "S": 1100.0}  # SPEC 4.2


def _norm_config() -> str:
    return "ltv_mpc"  # SPEC 4.3: normalise by the untuned controller


@pytest.fixture(scope="module")
def slew_objective():
    return make_objective("slew", "ltv_mpc", norm_config=_norm_config())


# ---------------------------------------------------------------------------- the loop and J
@pytest.mark.parametrize("axis,config,case", [("slew", "pltv_mpc", 0), ("pitch", "pid", 0),
                                              ("slew", "pltv_mpc", 2), ("pitch", "pltv_mpc", 2)])
def test_objective_loop_equals_the_offline_simulator(axis, config, case):
    """Also on the field case: the same off-nominal plant and the same noise draws (seed 0)."""
    sc = TUNING_CASES[axis][case]
    res = simulate(sc, config, axes=(axis,))
    out = run_axis(axis, sc, load_config(config))
    assert out.complete
    tr = res.axes[axis]
    np.testing.assert_array_equal(out.t, tr.t)
    np.testing.assert_array_equal(out.r, tr.r)
    np.testing.assert_array_equal(out.y, tr.y)
    np.testing.assert_array_equal(out.u, tr.u)


def test_default_cases_are_the_step_test_and_the_precision_cases(slew_objective):
    obj, info = slew_objective
    assert isinstance(obj, CaseSumObjective)
    assert obj.scenarios == TUNING_CASES["slew"] == ("step_slew", "tune_slew", "tune_slew_field")
    assert TUNING_SCENARIO["slew"] in obj.scenarios
    for c in obj.cases:
        assert c.axis == "slew" and c.base == obj.base


def test_improved_objective_is_normalised_per_case_by_the_untuned_controller(slew_objective):
    from dataclasses import replace

    obj, info = slew_objective
    w = objective_weights().weights
    assert info["norm_config"] == "ltv_mpc"
    floor = FINAL_ERROR_FLOOR["slew"]
    for case, ci in zip(obj.cases, info["cases"], strict=True):
        assert case.weights == pytest.approx(w) and sum(w) == pytest.approx(1.0)
        t = ci["norm_terms"]
        assert t["ITAE"] > 0 and 0 < t["U2"] < 0.020**2 * 3.0 and t["E_T"] >= 0  # U2 in A^2 s over 3 s
        # J of the normalising controller on its own case is the sum of the weights: 1
        assert case.cost_of_terms(t) == pytest.approx(1.0, rel=1e-12)
        # a final error below the sensor resolution counts as the resolution: no reward below it
        assert case.final_floor == floor
        tiny = case.cost_of_terms({**t, "E_T": 0.0})
        assert tiny == pytest.approx(w[0] + w[1] + w[2] * floor / max(t["E_T"], floor), rel=1e-12)
        assert case.cost_of_terms({**t, "E_T": 10 * floor}) > tiny
    # the precision case is a different test: its ITAE normaliser is orders of magnitude smaller
    assert info["cases"][1]["norm_terms"]["ITAE"] < 0.1 * info["cases"][0]["norm_terms"]["ITAE"]
    # the untuned controller's own values score J = number of cases (1 per case)
    norm = load_config(info["norm_config"])
    own = {k: getattr(norm.axis("slew").get("mpc"), k) for k in PAPER_OPTIMUM}
    ev = obj.with_base(norm).evaluate(own)
    assert ev["complete"] and ev["cost"] == pytest.approx(len(obj.cases), rel=1e-12) and len(obj.cases) == 3
    assert [c["cost"] for c in ev["cases"]] == pytest.approx([1.0, 1.0, 1.0], rel=1e-12)
    assert replace(obj.cases[0], base=norm).evaluate(own)["cost"] == pytest.approx(1.0, rel=1e-12)


def test_early_stop_returns_a_lower_bound_above_the_bound(slew_objective):
    obj, _ = slew_objective
    p = {"Np": 15, "Nc": 5, "Q": 2e14, "R": 8e4, "S": 600.0}
    full = obj.evaluate(p)
    assert full["complete"]
    listed = [c["cost"] for c in full["cases"]]
    assert [c["scenario"] for c in full["cases"]] == list(obj.scenarios)
    assert full["cost"] == pytest.approx(sum(listed), rel=1e-12)
    # the cases run in obj.order (the field case first); a bound inside a case stops in that case
    c1, c2, c3 = (listed[i] for i in obj.order)
    for bound, n_cases in ((0.3 * c1, 1), (c1 + 0.3 * c2, 2), (c1 + c2 + 0.3 * c3, 3)):
        cut = obj.evaluate(p, bound=bound)
        assert cut["reason"] == "bound" and len(cut["cases"]) == n_cases
        assert {c["scenario"] for c in cut["cases"]} == {obj.scenarios[i] for i in obj.order[:n_cases]}
        assert bound < cut["cost"] <= full["cost"]
    # a bound the particle stays under changes nothing
    assert obj.evaluate(p, bound=2.0 * full["cost"])["cost"] == full["cost"]


def test_evaluation_order_puts_the_field_case_first_and_changes_no_result(slew_objective):
    obj, _ = slew_objective
    assert obj.scenarios[obj.order[0]] == "tune_slew_field"  # off-nominal plant and sensors
    assert sorted(obj.order) == [0, 1, 2]
    listed = CaseSumObjective(obj.cases, order=(0, 1, 2))
    space, opts = mpc_space(), PSOOptions(swarm_size=4, iterations=3)
    runs = [run_pso(o, space, opts, seed=8, progress=False, early_stop=es)
            for o, es in ((obj, True), (listed, True), (obj, False))]
    for r in runs[1:]:
        assert r.best_params == runs[0].best_params and r.best_cost == runs[0].best_cost
        np.testing.assert_array_equal(r.evaluated_x, runs[0].evaluated_x)
    # a complete evaluation costs the same float in any order; only stopped ones (lower bounds) differ
    full = runs[2].evaluated_costs
    for r in runs[:2]:
        same = r.evaluated_costs == full
        assert 0 < np.count_nonzero(~same) and np.all(r.evaluated_costs[~same] < full[~same])
    with pytest.raises(ValueError, match="permutation"):
        CaseSumObjective(obj.cases, order=(0, 0, 1))


def test_diverging_particle_gets_the_finite_penalty_not_a_crash(slew_objective):
    obj, _ = slew_objective
    from dataclasses import replace

    # any real step response exceeds 0.05 x the step height
    strict = CaseSumObjective(tuple(replace(c, divergence_factor=0.05, penalty=777.0) for c in obj.cases))
    ev = strict.evaluate(PAPER_OPTIMUM)
    assert ev["cost"] == 777.0 and ev["reason"] == "diverged" and not ev["complete"]


def test_bad_objective_settings_rejected(slew_objective):
    obj, _ = slew_objective
    with pytest.raises(ValueError, match="norms"):
        ClosedLoopObjective("improved", "slew", obj.base, "step_slew", norms=(0.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="kind"):
        ClosedLoopObjective("ise", "slew", obj.base, "step_slew")
    with pytest.raises(ValueError, match="unknown parameter"):
        mpc_space(overrides={"P": (1.0, 2.0)})
    with pytest.raises(ValueError, match="at least one case"):
        CaseSumObjective(())
    from dataclasses import replace

    with pytest.raises(ValueError, match="share"):
        CaseSumObjective((obj.cases[0], replace(obj.cases[1], weights=(1.0, 0.0, 0.0))))
    with pytest.raises(ValueError, match="penalty"):
        CaseSumObjective((obj.cases[0], replace(obj.cases[1], penalty=5.0)))
    with pytest.raises(ValueError, match="has no 'pitch' axis"):
        make_objective("pitch", "ltv_mpc", scenarios=["step_pitch", "tune_slew"])


def test_every_particle_config_is_valid_and_obeys_the_ranges(slew_objective):
    obj, _ = slew_objective
    space = mpc_space(tune_w0=True)
    xs = np.random.default_rng(1).random((300, space.dim))
    xs[:8] = np.array([[0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1], [1, 0, 1, 0, 1, 0], [0, 1, 0, 1, 0, 1]] * 2)
    for x in xs:
        p = space.decode(x)
        cfg = with_params(obj.base, "slew", p)  # validated by the configuration parser
        mp = cfg.axis("slew").get("mpc")
        assert 5 <= mp.Np <= 20 and 2 <= mp.Nc <= min(15, mp.Np)
        assert cfg.axis("slew").get("eso").w0 == pytest.approx(p["w0"])
        assert cfg.axis("pitch") == obj.base.axis("pitch")  # the other axis is untouched


# ---------------------------------------------------------------------------- backends
def test_dask_and_local_process_backends_identical_on_the_real_objective(slew_objective):
    from distributed import Client, LocalCluster

    obj, _ = slew_objective
    space, opts = mpc_space(), PSOOptions(swarm_size=3, iterations=2)
    with ProcessBackend(workers=2) as pb:
        local = run_pso(obj, space, opts, seed=21, backend=pb, progress=False, problem=obj.describe())
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        dask = run_pso(obj, space, opts, seed=21, backend=DaskBackend(client=client), progress=False,
                       problem=obj.describe())
    assert local.best_params == dask.best_params and local.best_cost == dask.best_cost
    np.testing.assert_array_equal(local.evaluated_x, dask.evaluated_x)
    np.testing.assert_array_equal(local.evaluated_costs, dask.evaluated_costs)


# ---------------------------------------------------------------------------- CLI
def _tune(tmp_path, *extra):
    args = ["--controller", "mpc", "--axis", "slew", "--swarm", "3", "--iterations", "3", "--seed", "5",
            "--workers", "1", "--norm-config", _norm_config(), "--no-validate", "--no-progress",
            "--out", str(tmp_path), *extra]
    assert tune_main(args) == 0
    return (yaml.safe_load((tmp_path / "pltv_mpc.yaml").read_text()),
            json.loads((tmp_path / "pltv_mpc.json").read_text()))


def test_cli_outputs_load_in_the_controller_config_loader(tmp_path, capsys):
    data, record = _tune(tmp_path)
    out = capsys.readouterr().out
    assert "AHP weights: tracking=" in out and "CR=" in out
    assert "on step_slew" in out and "on tune_slew" in out  # both default cases, each normalised
    path = tmp_path / "pltv_mpc.yaml"
    cfg = load_config(path)  # the configuration loader reads the file as is
    best = record["axes"]["slew"]["pso"]["best_params"]
    mp = cfg.axis("slew").get("mpc")
    assert {k: getattr(mp, k) for k in best} == best
    # the file inherits the untuned base and holds only the tuned values of the tuned axis
    body = data["/**"]["ros__parameters"]
    assert list(data) == ["/**"] and body["kind"] == "eso_mpc" and body["inherits"] == "ltv_mpc"
    assert body["config_name"] == "pltv_mpc" and "pitch" not in body
    assert body["slew"] == {"mpc": best}
    base = load_config("ltv_mpc")
    assert cfg.inherits == "ltv_mpc" and cfg.axis("pitch") == base.axis("pitch")
    for sec in ("eso", "friction", "deadzone", "standstill"):
        assert cfg.axis("slew").get(sec) == base.axis("slew").get(sec)
    # the node's path: flat ROS parameters (slew.mpc.Np, ...) back into a configuration
    flat = {**flatten_axis(cfg, "slew"), **flatten_axis(cfg, "pitch")}
    again = config_from_parameters(flat, "eso_mpc")
    assert again.axis("slew").get("mpc") == mp
    # ... also from only the file's own values on top of its base
    own = {f"slew.mpc.{k}": v for k, v in best.items()}
    assert config_from_parameters(own, "eso_mpc", inherits="ltv_mpc").axes == cfg.axes
    make_controller("slew", path)
    for name in ("pltv_mpc_slew_checkpoint.json", "pltv_mpc_slew_convergence.png"):
        assert (tmp_path / name).stat().st_size > 0
    hist = record["axes"]["slew"]["pso"]
    assert len(hist["history"]) == 3 and len(hist["evaluations"]["costs"]) == 9
    assert np.all(np.diff([h["best_cost"] for h in hist["history"]]) <= 0)
    # particle 0 is the base (untuned ltv_mpc), particle 1 the paper's optimum: never worse than either
    names, params = hist["evaluations"]["names"], hist["evaluations"]["params"]
    base_mpc = base.axis("slew").get("mpc")
    assert dict(zip(names, params[0], strict=True)) == {k: getattr(base_mpc, k) for k in PAPER_OPTIMUM}
    assert dict(zip(names, params[1], strict=True)) == PAPER_OPTIMUM
    assert hist["evaluations"]["costs"][0] == pytest.approx(3.0, rel=1e-12)  # 1 per case for the base
    assert hist["best_cost"] <= min(hist["evaluations"]["costs"][:2])
    assert record["base"] == "ltv_mpc"
    assert set(record["axes"]["slew"]["best_terms"]) == set(TUNING_CASES["slew"])


def test_cli_scenario_option_is_repeatable_and_replaces_the_cases(tmp_path, capsys):
    data, record = _tune(tmp_path, "--scenario", "tune_slew", "--iterations", "1", "--swarm", "2")
    out = capsys.readouterr().out
    assert "on tune_slew" in out and "on step_slew" not in out
    assert record["axes"]["slew"]["info"]["scenarios"] == ["tune_slew"]
    _, record = _tune(tmp_path / "two", "--scenario", "step_slew", "--scenario", "tune_slew",
                      "--iterations", "1", "--swarm", "2")
    assert record["axes"]["slew"]["info"]["scenarios"] == ["step_slew", "tune_slew"]


def test_cli_resume_after_a_stop_gives_the_uninterrupted_result(tmp_path):
    full_dir, part_dir = tmp_path / "full", tmp_path / "part"
    full, full_rec = _tune(full_dir)
    _tune(part_dir, "--max-iterations", "1")
    resumed, rec = _tune(part_dir, "--resume")
    assert resumed["/**"]["ros__parameters"]["slew"] == full["/**"]["ros__parameters"]["slew"]
    a, b = full_rec["axes"]["slew"]["pso"], rec["axes"]["slew"]["pso"]
    assert a["evaluations"] == b["evaluations"]
    assert a["history"][-1]["best_cost"] == b["history"][-1]["best_cost"]


def test_cli_rejects_bad_input(tmp_path, capsys):
    assert tune_main(["--controller", "pid", "--base", "pltv_mpc", "--out", str(tmp_path)]) == 2
    assert "needs 'pid'" in capsys.readouterr().err
    assert tune_main(["--range", "Q=2e10", "--out", str(tmp_path)]) == 2
    assert tune_main(["--axis", "pitch", "--scenario", "step_slew", "--workers", "1",
                      "--out", str(tmp_path)]) == 2
    assert "has no 'pitch' axis" in capsys.readouterr().err
    assert tune_main(["--controller", "mpc", "--name", "ltv_mpc", "--workers", "1",
                      "--out", str(tmp_path)]) == 2
    assert "inherit from itself" in capsys.readouterr().err


# ---------------------------------------------------------------------------- shipped sets
def test_pltv_mpc_tuned_set_is_one_name():
    """One PLTV-MPC: pltv_mpc is the PSO-tuned set on top of ltv_mpc (no pltv_mpc_tuned)."""
    assert "pltv_mpc_tuned" not in list_configs()
    cfg = load_config("pltv_mpc")
    assert cfg.inherits == "ltv_mpc" and "PSO-tuned" in cfg.description


@pytest.mark.parametrize("kind", ["pid", "adrc"])
@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_shipped_baselines_tuned_by_itae_beat_the_paper_gains(kind, axis):
    name = f"{kind}_tuned"
    obj, info = make_objective(axis, name, norm_config=kind)
    assert obj.scenarios == TUNING_CASES[axis]
    section = obj.base.axis(axis).get(kind)
    from dataclasses import fields

    own = {f.name: getattr(section, f.name) for f in fields(section)
           if f.name in ("Kp", "Ki", "Kd", "k1", "k2", "k3", "b0", "w", "r0")}
    ev = obj.evaluate(own)
    # J = sum over the cases of ITAE / ITAE(paper gains) on the same case: 1 per case for the paper gains
    assert ev["complete"] and ev["cost"] < 1.0 * len(obj.cases)
    for c, ci in zip(ev["cases"], info["cases"], strict=True):
        assert c["terms"]["ITAE"] < ci["norm_terms"]["ITAE"], c["scenario"]
    assert load_config(name).inherits == kind
