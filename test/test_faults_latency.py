"""Fault: sensor latency of 2, 5 and 10 ms in realtime mode (plant's ``sensors.delay_periods``).

Four runs of the real graph (launcher ``run_graph``: plant, controller, recorder processes,
realtime, 1 kHz) on the fault_move scenario: no added delay, 2, 5 and 10 periods. The
controller's model knows nothing of the delay. Asserted for every delay: the run completes
with finite currents within the limit. Without delay and with 2 ms: no runaway, i.e. after the
move the error stays below ``RUNAWAY_BOUND`` (a tenth of the move), what holds whatever the
scheduler does. Reported, not asserted: whether the axis settles or keeps a limit cycle, whether
the oscillation grows towards the end, MEAE, max |e| and the degradation relative to no delay.
On the wall clock of a loaded 2-core machine the slew axis can keep a limit cycle of a few mrad
even at 2 ms (1-2 periods of transport delay add to the sensor delay) while the offline
simulation with the same delay settles: that is a tracking-quality figure (benchmarks, README),
not a safety property.

Then the same scenario with 5 and 10 ms and the shipped PSO-tuned controller told the delay (SPEC
4.5): both axes settle in the final hold where the machine ran the loop.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import rosgraph
from drillarm_bringup.analysis import load_run, score_run
from drillarm_bringup.launcher import RunSpec, run_graph
from faultkit import FAULT_CONTROLLER, RUNAWAY_BOUND, U_MAX, realtime_shortfall, record_figure, write_scenario

pytestmark = [pytest.mark.timeout(900), pytest.mark.graph, pytest.mark.realtime, pytest.mark.slow]

DELAYS = (0, 2, 5, 10)
SETTLED = {"slew": 1e-4, "pitch": 2e-5}
"""Settled at the end: |e| below this (rad, m) over the last 0.3 s (the move: 0.25 rad / 0.06 m); reported."""
T_MOVE_END = 3.0


def _tail(ax, t0: float, t1: float) -> np.ndarray:
    e = np.abs(ax.r - ax.y)[(ax.t >= t0) & (ax.t < t1)]
    return e[np.isfinite(e)]  # samples the controller did not answer have no reference in the bag


def _judge(ax, axis: str) -> dict:
    end = float(ax.t[-1])
    after = _tail(ax, T_MOVE_END + 0.2, end + 1e-9)
    last, before = _tail(ax, end - 0.5, end + 1e-9), _tail(ax, end - 1.0, end - 0.5)
    rms_last, rms_before = float(np.sqrt(np.mean(last**2))), float(np.sqrt(np.mean(before**2)))
    top = float(np.max(after)) if after.size else math.inf  # no answered sample after the move: not bounded
    bounded = top < RUNAWAY_BOUND[axis]
    not_growing = rms_last <= 3.0 * rms_before + SETTLED[axis]
    return {"settled": bool(last.size and np.max(last[-300:]) < SETTLED[axis]), "bounded": bool(bounded),
            "not_growing": bool(not_growing),
            "max_abs_error_after_move": top, "rms_error_last_0.5s": rms_last,
            "u_std_last_0.5s_mA": float(np.std(ax.u_applied[ax.t >= end - 0.5]) * 1e3)}


def _runs(tmp_path, monkeypatch, cases: dict[int, tuple[str, dict]]):
    """Realtime fault_move through the graph for each ``cases`` entry, sensor delay (periods) ->
    (controller, controller parameters); yields (delay, bag, run, score) with safety (finite currents
    within the limit at the valve) asserted on each."""
    scn = write_scenario(tmp_path, duration_s=4.5)
    with rosgraph.lease_domain() as lease:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        for d, (controller, params) in cases.items():
            spec = RunSpec(scenario=str(scn), controller=controller, mode="realtime",
                           out_dir=tmp_path / f"delay_{d}", progress=False,
                           plant_params={"sensors.delay_periods": d}, controller_params=params)
            bag = run_graph(spec)
            run = load_run(bag)
            for ax in run.axes.values():
                assert np.all(np.isfinite(ax.u_applied)) and np.max(np.abs(ax.u_applied)) <= U_MAX
            yield d, bag, run, score_run(run)


def test_sensor_latency_realtime(tmp_path, monkeypatch):
    res: dict[int, dict] = {}
    for d, bag, run, s in _runs(tmp_path, monkeypatch, {d: (FAULT_CONTROLLER, {}) for d in DELAYS}):
        out = {}
        for a, ax in run.axes.items():
            m = s["axes"][a]
            out[a] = {"MEAE": m["MEAE"], "max_abs_error": m["max_abs_error"], **_judge(ax, a)}
        out["realtime_shortfall"] = realtime_shortfall(bag, run.axes)
        lat = s["latency"].get("slew", {})
        out["command_latency_median_ms"] = lat.get("command_latency_median_s", float("nan")) * 1e3
        res[d] = out
    for a in ("slew", "pitch"):
        for d in (0, 2):
            if not res[d]["realtime_shortfall"]:
                assert res[d][a]["bounded"], f"{a}: runaway with {d} ms sensor delay: {res[d][a]}"
    figs = {f"{d}ms": r for d, r in res.items()}
    for d in DELAYS[1:]:
        for a in ("slew", "pitch"):
            figs[f"{d}ms"][a]["MEAE_vs_no_delay"] = res[d][a]["MEAE"] / res[0][a]["MEAE"]
    record_figure("sensor_latency", "sensor delay 2 / 5 / 10 ms (realtime, plant sensors.delay_periods)",
                  "controller model unaware of the delay; tracking degrades with the delay; 0 and 2 ms "
                  "stay bounded (no runaway)",
                  figs)
    short = [f"{d} ms: {res[d]['realtime_shortfall']}" for d in (0, 2) if res[d]["realtime_shortfall"]]
    if short:
        pytest.skip("; ".join(short))


COMPENSATED = (5, 10)
"""Sensor delays (periods) run with a controller that knows them (``delay.measurement_periods``)."""
COMPENSATED_CONTROLLER = "pltv_mpc"
"""The shipped default, PSO-tuned."""
GOAL = {"slew": 5e-5, "pitch": 2e-5}
"""The paper's accuracy, rad / m (the delay acceptance's goal): a hold whose peak-to-peak exceeds twice
this is a limit cycle, and a settled axis ends within it (fault_move's sensors are ideal, so the
sensor's resolution adds nothing)."""


def test_sensor_latency_compensated_realtime(tmp_path, monkeypatch):
    """The delay-compensating controller (SPEC 4.5) in real time, the shipped PSO-tuned set told the
    delay: with 5 and 10 ms of sensor delay both axes settle in the final hold, without a limit cycle,
    where the machine ran the loop (safety asserted always). (The paper-optimum set the other fault
    tests run keeps a 1 mrad slew limit cycle at 10 ms on this scenario, offline too: README.)"""
    res: dict[int, dict] = {}
    cases = {d: (COMPENSATED_CONTROLLER, {f"{a}.delay.measurement_periods": d for a in ("slew", "pitch")})
             for d in COMPENSATED}
    for d, bag, run, s in _runs(tmp_path, monkeypatch, cases):
        out: dict = {"realtime_shortfall": realtime_shortfall(bag, run.axes)}
        for a, ax in run.axes.items():
            hold, end = ax.t >= T_MOVE_END + 0.3, float(ax.t[-1])
            out[a] = {"MEAE": s["axes"][a]["MEAE"], "hold_pp": float(np.ptp(ax.y[hold])),
                      "end_abs_error": float(np.max(_tail(ax, end - 0.3, end + 1e-9)))}
        res[d] = out
    record_figure("sensor_latency_compensated",
                  "sensor delay 5 / 10 ms, controller told the delay (realtime)",
                  "delayed ESO + prediction over the delay (SPEC 4.5), tuned set; both settle in the "
                  "final hold", {f"{d}ms": r for d, r in res.items()})
    judged = [d for d in COMPENSATED if not res[d]["realtime_shortfall"]]
    for d in judged:
        for a in ("slew", "pitch"):
            f = res[d][a]
            assert f["hold_pp"] < 2.0 * GOAL[a], (d, a, f)
            assert f["end_abs_error"] < GOAL[a], (d, a, f)
    if not judged:
        pytest.skip("; ".join(f"{d} ms: {res[d]['realtime_shortfall']}" for d in COMPENSATED))
