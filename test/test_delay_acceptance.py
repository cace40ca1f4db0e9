"""Acceptance of the delay compensation offline (SPEC 4.5; README "Sensor and transport delay").

The plant delays every sample by ``sensors.delay_periods`` (SPEC 2.6); the shipped controller
(pltv_mpc) gets the delay as ``delay.measurement_periods``. Goals (the issue's, not numbers of an
earlier run):

- paper_slew / paper_pitch with 10 ms: MEAE <= 5e-5 rad / 2e-5 m (the paper's accuracy);
- no limit cycle up to 20 ms: every hold's position swings peak-to-peak by less than twice that
  accuracy goal over its last 5 s (a hold that swings more cannot meet the goal; the
  delay-unaware controller swings by mrad / mm);
- bolt_pattern (noisy sensors, off-nominal plant) with 5 ms: every hole settled (|r - y| over the
  last second of each dwell within 10 sensor counts + 5 noise sigma, what the controller can
  resolve), MEAE within 3x of the no-delay run;
- the delay parameter wrong by -50 % and +50 % at 10 ms: still stable (no divergence, no limit
  cycle by :func:`simulate.axis_status`); the MEAE is printed.

Goals not met yet are marked xfail(strict=True) with the measured figure in the reason: they
fail the suite once they start to pass, so the mark cannot outlive the fix.

The runs are independent simulations, made two at a time (the machine's two cores).
"""
from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
from drillarm_bringup.metrics import dwell_end_errors
from drillarm_control.configs import load_config
from drillarm_plant.scenarios import load_scenario
from drillarm_sim.simulate import hold_windows, simulate

pytestmark = [pytest.mark.timeout(3600), pytest.mark.slow]

GOAL = {"slew": 5e-5, "pitch": 2e-5}
"""The paper's accuracy (issue goal at 10 ms): MEAE, rad / m."""
SETTLE_S = 1.0
RUNS = [  # (scenario, plant delay, model delay), periods of 1 ms
    ("paper_slew", 10, 10), ("paper_pitch", 10, 10), ("bolt_pattern", 0, 0), ("bolt_pattern", 5, 5),
    ("paper_slew", 20, 20), ("paper_pitch", 20, 20),
    ("paper_slew", 10, 5), ("paper_slew", 10, 15), ("paper_pitch", 10, 5), ("paper_pitch", 10, 15),
    ("bolt_pattern", 20, 20),
]


def _config(d: int):
    cfg = load_config("pltv_mpc")
    axes = {a: replace(ac, sections={**ac.sections, "delay": replace(ac.get("delay"), measurement_periods=d)
                                     .validate()}) for a, ac in cfg.axes.items()}
    return replace(cfg, axes=axes)


def _dwell_errors(tr) -> list[float]:
    """max |r - y| over the last SETTLE_S of every dwell of at least 2 SETTLE_S, rad or m."""
    return dwell_end_errors(tr.t, tr.r, tr.y, SETTLE_S)


def _run(case: tuple[str, int, int]) -> dict:
    scenario, d_plant, d_model = case
    sc = load_scenario(scenario)
    res = simulate(sc, _config(d_model), sensor_params=replace(sc.sensor_params(), delay_periods=d_plant))
    out = {}
    for a, tr in res.axes.items():
        pp = []
        for (t0, t1) in hold_windows(tr):
            sel = (tr.t >= t0) & (tr.t <= t1)
            pp.append(float(np.ptp(tr.y[sel])))
        out[a] = {"status": tr.status, "MEAE": float(tr.metrics["MEAE"]), "hold_pp": pp,
                  "dwell": _dwell_errors(tr), "finite": bool(np.all(np.isfinite(tr.u)))}
    return out


@pytest.fixture(scope="module")
def runs() -> dict:
    out = {}
    with ProcessPoolExecutor(max_workers=2) as pool:
        for case, fig in zip(RUNS, pool.map(_run, RUNS), strict=True):
            out[case] = fig
            # the figures of the README table (pytest -s shows them)
            print(f"\n{case[0]} plant {case[1]} ms, model {case[2]} ms: " + "; ".join(
                f"{a} {f['status']} MEAE {f['MEAE']:.2e} hold p-p "
                f"{max(f['hold_pp']) if f['hold_pp'] else float('nan'):.1e} dwell worst "
                f"{max(f['dwell']) if f['dwell'] else float('nan'):.1e}" for a, f in fig.items()), flush=True)
    return out


def _settle_tolerance(axis: str) -> float:
    sp = load_scenario("bolt_pattern").sensor_params()
    if axis == "slew":
        return 10.0 * 2.0 * math.pi / 2 ** sp.encoder_bits + 5.0 * sp.encoder_noise_rad
    return 10.0 * sp.displacement_resolution_m + 5.0 * sp.displacement_noise_m


def _no_limit_cycle(fig: dict, axis: str, label: str) -> None:
    assert fig["finite"] and fig["status"] == "ok", (label, fig)
    assert fig["hold_pp"], label
    assert max(fig["hold_pp"]) < 2.0 * GOAL[axis], (label, fig["hold_pp"])


@pytest.mark.parametrize("scenario, axis", [("paper_slew", "slew"), ("paper_pitch", "pitch")])
def test_paper_accuracy_with_10_ms(runs, scenario, axis):
    fig = runs[(scenario, 10, 10)][axis]
    _no_limit_cycle(fig, axis, f"{scenario} 10 ms")
    assert fig["MEAE"] <= GOAL[axis], fig


@pytest.mark.parametrize("scenario, axis", [("paper_slew", "slew"), ("paper_pitch", "pitch")])
def test_no_limit_cycle_with_20_ms(runs, scenario, axis):
    _no_limit_cycle(runs[(scenario, 20, 20)][axis], axis, f"{scenario} 20 ms")


@pytest.mark.parametrize("scenario, axis", [("paper_slew", "slew"), ("paper_pitch", "pitch")])
@pytest.mark.parametrize("d_model", [5, 15])
def test_wrong_delay_parameter_stays_stable(runs, scenario, axis, d_model):
    fig = runs[(scenario, 10, d_model)][axis]
    assert fig["finite"] and fig["status"] == "ok", (scenario, d_model, fig)
    print(f"{scenario} plant 10 ms, model {d_model} ms: MEAE {fig['MEAE']:.2e}")


@pytest.mark.parametrize("axis", [
    "slew",
    pytest.param("pitch", marks=pytest.mark.xfail(
        strict=True, reason="not met yet: worst end-of-dwell |e| 1.9e-5 m > 1.5e-5 (2 of 3 holes), MEAE 4.6x "
                            "no-delay: a slip completes its ~43 um jump in 3.8 ms, before the 5 ms delay "
                            "shows it"))])
def test_bolt_pattern_settles_at_every_hole_with_5_ms(runs, axis):
    ref, fig = runs[("bolt_pattern", 0, 0)][axis], runs[("bolt_pattern", 5, 5)][axis]
    tol = _settle_tolerance(axis)
    assert fig["finite"] and fig["status"] == "ok", fig
    assert len(fig["dwell"]) == len(ref["dwell"]) >= 2
    assert max(fig["dwell"]) <= tol, (fig["dwell"], tol)
    assert fig["MEAE"] <= 3.0 * ref["MEAE"], (fig["MEAE"], ref["MEAE"])


@pytest.mark.parametrize("axis", [
    pytest.param("slew", marks=pytest.mark.xfail(
        strict=True, reason="not met yet: worst end-of-dwell |e| 1.4e-4 rad > 7.0e-5 (MEAE 1.7e-4)")),
    "pitch"])
def test_bolt_pattern_stays_settled_with_20_ms(runs, axis):
    """No limit cycle at 20 ms on the field case: every dwell ends settled."""
    fig = runs[("bolt_pattern", 20, 20)][axis]
    assert fig["finite"] and fig["status"] == "ok", fig
    assert max(fig["dwell"]) <= _settle_tolerance(axis), fig["dwell"]
