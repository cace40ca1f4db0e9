"""The paper's claims on this plant, with the shipped configurations (SPEC 7; issue acceptance).

Each 40 s validation run (paper_slew, paper_pitch) is simulated once per session and shared (simcache.py).
Names (configs/*.yaml): pltv_mpc = the PSO-tuned ESO + LTV-MPC + friction compensation,
pltv_mpc_paper = the paper's optimum weights, ltv_mpc = untuned (centre of the SPEC 4.3 box),
pltv_mpc_nofric = pltv_mpc with the friction model off, pid / adrc = the paper's gains,
pid_tuned / adrc_tuned = ITAE-tuned here. A claim that does not hold on this plant stays an
assertion marked xfail(strict=True) with the numbers in the reason (never a weakened bound).
"""

from __future__ import annotations

import pytest
from drillarm_control.configs import load_config
from drillarm_sim.objective import TUNING_CASES, TUNING_SCENARIO, make_objective, with_params

pytestmark = [pytest.mark.timeout(900), pytest.mark.slow,
              pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")]

SCENARIO = {"slew": "paper_slew", "pitch": "paper_pitch"}
CONFIGS = ("pltv_mpc", "pltv_mpc_paper", "ltv_mpc", "pltv_mpc_nofric",
           "pid", "pid_tuned", "adrc", "adrc_tuned")
PAPER_OPTIMUM = {"Np": 10, "Nc": 3, "Q": 2e12, "R": 8e4, "S": 1100.0}  # SPEC 4.2
ACCURACY_GOAL = {"slew": 5e-5, "pitch": 2e-5}  # issue: tuned PLTV-MPC MEAE, rad / m
BASELINES = ("pid", "adrc", "pid_tuned", "adrc_tuned")


@pytest.fixture(scope="module")
def runs(shared_sim):
    """(config, axis) -> AxisTrace of the axis's 40 s scenario (shared with test_control_closed_loop)."""
    return {(cfg, axis): shared_sim(sc, cfg, axes=(axis,)).axes[axis]
            for axis, sc in SCENARIO.items() for cfg in CONFIGS}


def _meae(runs, cfg, axis) -> float:
    return runs[(cfg, axis)].metrics["MEAE"]


# ---------------------------------------------------------------------------- PSO tuning
def _tuned_vs_paper(axis: str, scenarios) -> tuple[float, float]:
    tuned = load_config("pltv_mpc")
    obj, _ = make_objective(axis, tuned, norm_config="ltv_mpc", scenarios=scenarios)
    mp = tuned.axis(axis).get("mpc")
    j_tuned = obj.evaluate({k: getattr(mp, k) for k in PAPER_OPTIMUM})
    j_paper = obj.with_base(with_params(tuned, axis, PAPER_OPTIMUM)).evaluate(PAPER_OPTIMUM)
    assert j_tuned["complete"] and j_paper["complete"]
    return j_tuned["cost"], j_paper["cost"]


@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_tuned_set_beats_the_paper_optimum_on_the_tuning_objective(axis):
    """J summed over the tuning cases (step test, precision case, field case), each normalised by ltv_mpc."""
    assert TUNING_CASES[axis][0] == TUNING_SCENARIO[axis]
    j_tuned, j_paper = _tuned_vs_paper(axis, None)
    assert j_tuned < j_paper


@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_tuned_set_beats_the_paper_optimum_on_the_step_test(axis):
    """The improved objective on the SPEC 4.3 step test alone (what the paper tunes on)."""
    j_tuned, j_paper = _tuned_vs_paper(axis, TUNING_SCENARIO[axis])
    assert j_tuned < j_paper


@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_pso_tuning_lowers_meae_and_meets_the_accuracy_goal(runs, axis):
    """SPEC 7 Tables 2-3: PLTV-MPC (tuned) below LTV-MPC (untuned); issue goal on the MEAE."""
    tr = runs[("pltv_mpc", axis)]
    assert tr.status == "ok"
    assert _meae(runs, "pltv_mpc", axis) < _meae(runs, "ltv_mpc", axis)
    assert _meae(runs, "pltv_mpc", axis) <= ACCURACY_GOAL[axis]


@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_tuned_set_is_more_accurate_than_the_paper_optimum(runs, axis):
    assert _meae(runs, "pltv_mpc", axis) < _meae(runs, "pltv_mpc_paper", axis)


# ---------------------------------------------------------------------------- friction compensation
@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_friction_compensation_lowers_meae(runs, axis):
    """SPEC 7 Tables 4-5: the same tuned controller with the friction model off is worse."""
    assert _meae(runs, "pltv_mpc", axis) < _meae(runs, "pltv_mpc_nofric", axis)


# ---------------------------------------------------------------------------- baselines
@pytest.mark.parametrize("base", BASELINES)
@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_pltv_mpc_beats_the_baselines_in_meae_and_iae(runs, axis, base):
    """SPEC 7 Tables 6-7, with both gain sets of PID and ADRC (paper's and ITAE-tuned here)."""
    m, b = runs[("pltv_mpc", axis)].metrics, runs[(base, axis)].metrics
    assert m["MEAE"] < b["MEAE"]
    assert m["IAE"] < b["IAE"]


@pytest.mark.parametrize("kind", ["pid", "adrc"])
@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_itae_tuning_makes_the_baselines_stable_and_better(runs, axis, kind):
    tuned, paper = runs[(f"{kind}_tuned", axis)], runs[(kind, axis)]
    assert tuned.status == "ok" and paper.status != "ok"   # the paper's gains: limit cycle / unstable here
    assert tuned.metrics["MEAE"] < paper.metrics["MEAE"]
