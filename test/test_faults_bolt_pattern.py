"""Field case through the graph: bolt_pattern (plant off nominal, real sensors) in lockstep.

PLTV-MPC (the shipped PSO-tuned ``pltv_mpc`` and the paper's optimum ``pltv_mpc_paper``),
PID and ADRC with the paper's gains, and the re-tuned baselines when shipped (pid_tuned,
adrc_tuned), each through the real graph (launcher ``run_graph``: plant, controller,
recorder processes). The first ``DRILLARM_FAULT_BOLT_S`` seconds (default 8: the drill-feed
load steps at 1 s and the first slew move 4-8 s; 44 for the whole pattern) keep the suite
short. Asserted: every run completes with finite currents within the limit (an unstable
baseline is reported, not a crash); both PLTV-MPC sets stay stable (max |e| below a tenth
of the moves) and settle (|e| at the end of the window). Figures: MEAE,
max |e|, final |e|, stable and settled per axis and controller.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
import rosgraph
from drillarm_bringup.analysis import load_run, score_run
from drillarm_bringup.launcher import LaunchError, RunSpec, run_graph
from drillarm_control.configs import list_configs
from faultkit import U_MAX, record_figure

pytestmark = [pytest.mark.timeout(1200), pytest.mark.graph, pytest.mark.slow]

DURATION_S = float(os.environ.get("DRILLARM_FAULT_BOLT_S", "8"))
CONTROLLERS = [c for c in ("pltv_mpc", "pltv_mpc_paper", "pid", "adrc")
               + (("pid_tuned", "adrc_tuned") if os.environ.get("DRILLARM_FAULT_BOLT_ALL") else ())
               if c in list_configs()]
"""The re-tuned baselines too with DRILLARM_FAULT_BOLT_ALL=1 (figures only; kept out of the suite's time)."""
BOUNDED = {"slew": 0.04, "pitch": 0.007}
"""Stable: max |e| below a tenth of the pattern's moves (0.4 rad, 0.07 m), rad / m."""
SETTLED = {"slew": 1e-3, "pitch": 2e-4}
"""Settled: |e| at the end of the window below this (a dwell at a hole), rad / m."""


def test_bolt_pattern_controllers_through_the_graph(tmp_path, monkeypatch):
    figs: dict[str, dict] = {}
    with rosgraph.lease_domain() as lease:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        for c in CONTROLLERS:
            # lockstep_timeout_s 30: a loaded machine's stall must not turn the run into a free run
            spec = RunSpec(scenario="bolt_pattern", controller=c, mode="lockstep", out_dir=tmp_path / c,
                           progress=False,
                           plant_params={"duration_s": DURATION_S, "lockstep_timeout_s": 30.0})
            try:
                bag = run_graph(spec)
            except LaunchError as exc:  # a node died: that is a failure for any controller
                pytest.fail(f"{c}: {exc}")
            run = load_run(bag)
            s = score_run(run)
            figs[c] = {}
            for a, ax in run.axes.items():
                assert ax.t.size == round(DURATION_S * 1000), (c, a, ax.t.size)
                assert np.all(np.isfinite(ax.u_applied)) and np.max(np.abs(ax.u_applied)) <= U_MAX
                m = s["axes"][a]
                figs[c][a] = {"MEAE": m["MEAE"], "max_abs_error": m["max_abs_error"],
                              "final_abs_error": m["final_abs_error"],
                              "stable": bool(m["max_abs_error"] < BOUNDED[a]),
                              "settled": bool(m["final_abs_error"] < SETTLED[a])}
    for a in ("slew", "pitch"):
        # PLTV-MPC, the shipped PSO-tuned set (tuned with this field plant in its objective) and the
        # paper's optimum: stable and settled
        for c in ("pltv_mpc", "pltv_mpc_paper"):
            assert figs[c][a]["stable"], f"{c} not stable ({a}): {figs[c][a]}"
            assert figs[c][a]["settled"], f"{c} not settled ({a}): {figs[c][a]}"
    record_figure("bolt_pattern", f"bolt_pattern field case, first {DURATION_S:g} s (lockstep, graph)",
                  "PLTV-MPC stays stable; baselines reported as they are (paper gains may be unstable)",
                  {"duration_s": DURATION_S, "controllers": figs})
