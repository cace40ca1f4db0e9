"""Closed-loop acceptance of the controller core on the real plant (drillarm_plant).

Each 40 s scenario is simulated once per module (module-scoped fixtures) and shared.
Assertions are behaviour: accuracy bounds of the brief, limits, standstill, ordering.
"""
from __future__ import annotations

import numpy as np
import pytest
from drillarm_control.base import DivergenceMonitor
from drillarm_control.model import build_model
from drillarm_plant.scenarios import load_scenario
from drillarm_sim.simulate import (
    DIVERGENCE_MARGIN,
    axis_status,
    hold_windows,
    main,
    simulate,
)

pytestmark = pytest.mark.timeout(900)

U_MAX, DU_MAX = 0.020, 0.005


@pytest.fixture(scope="module")
def runs(shared_sim):
    # the 40 s runs of test_claims (made once per session, simcache.py)
    out = {}
    for cfg in ("pltv_mpc", "pltv_mpc_nofric"):
        for sc in ("paper_slew", "paper_pitch"):
            out[(cfg, sc)] = shared_sim(sc, cfg)
    return out


@pytest.fixture(scope="module")
def bolt():
    """The field case (SPEC 5): plant off nominal, sensor resolution and noise on."""
    return simulate("bolt_pattern", "pltv_mpc")


@pytest.fixture(scope="module")
def baselines(shared_sim):
    # the baselines are cheap (no QP): full 40 s runs, shared with test_claims
    return {(cfg, sc): shared_sim(sc, cfg)
            for cfg in ("pid", "adrc") for sc in ("paper_slew", "paper_pitch")}


def _axis(sc: str) -> str:
    return "slew" if "slew" in sc else "pitch"


@pytest.mark.parametrize("sc, bound", [("paper_slew", 1e-4), ("paper_pitch", 5e-5)])
def test_pltv_mpc_accuracy_and_limits(runs, sc, bound):
    tr = runs[("pltv_mpc", sc)].axes[_axis(sc)]
    m = tr.metrics
    assert tr.status == "ok"
    assert m["MEAE"] <= bound
    assert np.all(np.isfinite(tr.u))
    assert np.max(np.abs(tr.u)) <= U_MAX * (1 + 1e-12)
    assert np.max(np.abs(np.diff(tr.u))) <= DU_MAX * (1 + 1e-9)
    assert m["u_violations"] == 0 and m["du_violations"] == 0
    # the plant never had to clamp a command
    assert np.array_equal(tr.u, tr.u_applied)


def _hold_pp(tr):
    out = []
    for (t0, t1) in hold_windows(tr):
        sel = (tr.t >= t0) & (tr.t <= t1)
        out.append(((t0, t1), float(np.ptp(tr.y[sel]))))
    return out


def test_no_hunting_in_any_hold(runs):
    """SPEC 4.2a: last 5 s of every hold: p-p < 50 urad / 20 um, the holds under the sine loads
    included (paper_pitch: 500 N at 1 Hz from 30 s exceeds the stiction margin F_s = 450 N)."""
    for sc, limit in (("paper_slew", 50e-6), ("paper_pitch", 20e-6)):
        tr = runs[("pltv_mpc", sc)].axes[_axis(sc)]
        holds = _hold_pp(tr)
        assert len(holds) == 2
        for (t0, t1), pp in holds:
            assert pp < limit, f"{sc} hold [{t0}, {t1}] p-p {pp:.3g}"


def test_sine_load_hold_needs_the_stiction_model(runs):
    """The pitch hold under the 500 N sine load keeps still only because slips re-centre the
    force target with the friction model's breakaway force; the same controller with the
    friction model off ('nofric') lets the load ratchet the stuck piston (standstill.py)."""
    pp = {cfg: _hold_pp(runs[(cfg, "paper_pitch")].axes["pitch"])[-1][1]
          for cfg in ("pltv_mpc", "pltv_mpc_nofric")}
    assert pp["pltv_mpc"] < 20e-6 < pp["pltv_mpc_nofric"], pp


_MOVE_WITH_LOAD = """
name: slew_load_move
description: "slow slew move, load step while sliding (test case)"
duration_s: 14.0
axes:
  slew:
    initial: 0.2
    moves:
      - {t0: 1.0, t1: 13.0, to: 1.4}
    load:
      - {kind: step, t: 7.0, amplitude: 2000.0}
"""


def test_eso_disturbance_follows_a_load_step_while_moving(tmp_path):
    """SPEC 4.1: z4 (x3' units) follows the true load mapped through the model.

    T_w = 2000 N m on the gear shaft -> d = -(C_im/(n J_t V)) T_w / n in rad/s^3. The step is
    applied while the axis slides: at standstill the paper scenario's step is carried by the
    stuck friction (|D_m p_L - T_L| < T_s) and is unobservable from position by any observer.
    Stated time: 0.1 s after the step z4 is within 5 %, after 0.3 s within 1 % of the mapped load.
    """
    path = tmp_path / "slew_load_move.yaml"
    path.write_text(_MOVE_WITH_LOAD)
    tr = simulate(str(path), "pltv_mpc", duration_s=9.0).axes["slew"]
    d = build_model("slew").load_to_disturbance(tr.load[-1]) - build_model("slew").load_to_disturbance(0.0)
    assert d < 0
    before = (tr.t > 5.5) & (tr.t < 6.9)
    assert abs(tr.z[before, 3].mean()) < 0.05 * abs(d)
    after = (tr.t >= 7.1) & (tr.t < 9.0)
    assert np.all(np.abs(tr.z[after, 3] - d) < 0.05 * abs(d))
    settled = (tr.t >= 7.3) & (tr.t < 9.0)
    assert np.all(np.abs(tr.z[settled, 3] - d) < 0.01 * abs(d))


def test_friction_compensation_beats_no_friction_compensation(runs):
    """MEAE(on) < MEAE(off) on both axes ('nofric' = the same controller, friction model off)."""
    ratios = {}
    for sc in ("paper_slew", "paper_pitch"):
        on = runs[("pltv_mpc", sc)].axes[_axis(sc)].metrics["MEAE"]
        off = runs[("pltv_mpc_nofric", sc)].axes[_axis(sc)].metrics["MEAE"]
        ratios[sc] = on / off
    print("MEAE ratio friction on/off:", ratios)
    assert ratios["paper_slew"] < 1.0
    assert ratios["paper_pitch"] < 1.0



def test_bolt_pattern_field_case_is_stable(bolt):
    """Off-nominal plant (J_t +20 %, beta_e -15 %, friction +30 %, dead zone +50 %) with sensor
    resolution and noise: PLTV-MPC stays stable on both axes (status ok, limits kept, error
    bounded by a small fraction of the travel, settled at the end, no hunting in the dwells)."""
    sc = load_scenario("bolt_pattern")
    for axis, settle, limit in (("slew", 1e-4, 50e-6), ("pitch", 5e-5, 20e-6)):
        tr = bolt.axes[axis]
        travel = max(sc.axes[axis].targets) - min(sc.axes[axis].targets)
        assert tr.status == "ok", axis
        assert tr.fallbacks <= 0.001 * tr.t.size, axis
        assert np.all(np.isfinite(tr.u)) and np.max(np.abs(tr.u)) <= U_MAX * (1 + 1e-12)
        assert np.max(np.abs(np.diff(tr.u))) <= DU_MAX * (1 + 1e-9)
        err = np.abs(tr.r - tr.y)
        assert np.max(err) < 0.1 * travel, axis
        assert np.max(err[tr.t > tr.t[-1] - 1.0]) < settle, axis
        for (t0, t1), pp in _hold_pp(tr):
            assert pp < limit, f"bolt {axis} hold [{t0}, {t1}] p-p {pp:.3g}"


@pytest.mark.parametrize("cfg", ["pid", "adrc"])
@pytest.mark.parametrize("sc", ["paper_slew", "paper_pitch"])
def test_baselines_run_with_paper_gains_and_report_status(baselines, cfg, sc):
    tr = baselines[(cfg, sc)].axes[_axis(sc)]
    assert tr.status in ("ok", "limit_cycle", "unstable")
    assert np.all(np.isfinite(tr.u)) and np.max(np.abs(tr.u)) <= U_MAX * (1 + 1e-12)
    # far behind the MPC whatever their status (SPEC 7 ordering)
    assert tr.metrics["MEAE"] > 10 * 1e-4 * (1.0 if sc == "paper_slew" else 0.5)


@pytest.mark.parametrize("cfg", ["ltv_mpc", "pid", "adrc", "pid_tuned", "adrc_tuned"])
def test_step_tests_are_not_flagged_unstable(cfg):
    """The first sample after a step has |e| = about the step height = the reference's whole
    excursion (the MPC's preview starts a little earlier); a loop that merely responds to it (even
    as slowly as the paper's gains) is not 'unstable'."""
    for sc in ("step_slew", "step_pitch"):
        tr = simulate(sc, cfg).axes[_axis(sc)]
        assert 0.9 * np.ptp(tr.r) < tr.metrics["max_abs_error"] <= np.ptp(tr.r) * (1 + 1e-9)
        assert tr.status == "ok", (sc, tr.status)


def test_axis_status_rules():
    t = np.arange(0.0, 12.0, 1e-3)
    r = np.where(t >= 1.0, 0.30, 0.20)                       # 0.1 rad step at 1 s, 11 s hold
    lo, hi = 0.0, 2.0
    m = DIVERGENCE_MARGIN * (hi - lo)
    lag = 0.30 - 0.1 * np.exp(-np.clip(t - 1.0, 0.0, None) / 0.5)
    y = np.where(t >= 1.0, lag, 0.20)
    assert axis_status(t, r, y, lo, hi) == "ok"
    assert axis_status(t, r, y, lo, hi, monitor_fired=True) == "unstable"
    assert axis_status(t, r, np.where(t > 5, np.nan, y), lo, hi) == "unstable"
    # overshoot below the margin is fine; running away beyond excursion + margin is not
    assert axis_status(t, r, np.where(t > 3, 0.30 + 0.9 * m, y), lo, hi) == "ok"
    assert axis_status(t, r, np.where(t > 3, 0.30 + 0.1 + 1.01 * m, y), lo, hi) == "unstable"
    # touching a hard stop the reference stays clear of (by > m/2) is divergence ...
    assert axis_status(t, r, np.where((t > 3) & (t < 3.1), 0.0, y), lo, hi) == "unstable"
    # ... not when the reference itself goes near that stop
    r2 = np.where(t >= 1.0, 0.05, 0.20)
    y2 = np.where(t >= 1.0, 0.05 + 0.15 * np.exp(-np.clip(t - 1.0, 0.0, None) / 0.5), 0.2)
    y2 = np.where((t > 3) & (t < 3.05), 0.0, y2)             # overshoots onto the 0 rad stop briefly
    assert axis_status(t, r2, y2, lo, hi) == "ok"
    # a hold whose last 5 s move more than 10 % of the excursion: limit cycle
    wobble = y + np.where(t > 6, 0.006 * np.sin(2 * np.pi * 4 * t), 0.0)
    assert axis_status(t, r, wobble, lo, hi) == "limit_cycle"


def test_divergence_monitor_tolerates_large_steps_and_flags_growth():
    mon = DivergenceMonitor(max_error=1.0, window=100)
    # a 1.5 rad step error worked off at 0.1 mrad per sample: never flagged
    assert not any(mon.check(1.5 - 1e-4 * k) for k in range(10000))
    mon.reset()
    # pinned above the bound (stuck at a stop far from the reference): flagged after the window
    flags = [mon.check(1.2) for _ in range(101)]
    assert not any(flags[:100]) and flags[100] and "without shrinking" in mon.reason
    mon.reset()
    growth = [mon.check(0.5 + 1e-3 * k) for k in range(1000)]   # crosses 1.0 at k = 500, grows on
    first = growth.index(True)
    assert 600 <= first <= 602 and all(growth[first:])
    mon.reset()
    assert mon.check(0.0, float("nan")) and mon.reason == "non-finite controller state"
    with pytest.raises(ValueError, match="window"):
        DivergenceMonitor(1.0, window=0)


def test_step_larger_than_the_monitor_bound_is_not_unstable(tmp_path):
    """A 1.4 rad step (above the baselines' default bound of half the 2 rad range) is worked off."""
    path = tmp_path / "big_step.yaml"
    path.write_text("name: big_step\ndescription: big slew step\nduration_s: 12.0\naxes:\n  slew:\n"
                    "    initial: 0.2\n    moves:\n      - {t0: 0.5, t1: 0.5, to: 1.6}\n    load: []\n")
    tr = simulate(str(path), "pid_tuned").axes["slew"]
    assert tr.metrics["max_abs_error"] > 1.0
    assert tr.status == "ok" and tr.metrics["final_abs_error"] < 1e-3


def test_paper_adrc_is_flagged_not_crashed(baselines):
    statuses = {sc: baselines[("adrc", sc)].axes[_axis(sc)].status for sc in ("paper_slew", "paper_pitch")}
    assert "ok" not in statuses.values(), statuses   # Routh-unstable gain set (k3 k2 < k1)


def test_offline_loop_is_deterministic():
    a = simulate("step_pitch", "pltv_mpc", duration_s=0.6)
    b = simulate("step_pitch", "pltv_mpc", duration_s=0.6)
    ta, tb = a.axes["pitch"], b.axes["pitch"]
    assert np.array_equal(ta.u, tb.u) and np.array_equal(ta.y, tb.y) and np.array_equal(ta.z, tb.z)


def test_cli_prints_metrics(capsys):
    assert main(["--scenario", "step_slew", "--controller", "pltv_mpc", "--duration", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "MEAE" in out and "slew" in out
    assert main(["--scenario", "step_slew", "--controller", "no_such_config"]) == 2
