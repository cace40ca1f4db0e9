#!/usr/bin/env python3
"""Benchmark of the controller core (brief, speed goals).

1. One control step of ESO + LTV-MPC, measured with perf_counter inside
   ``EsoMpcController.step`` in a closed loop on the real plant, next to OSQP's own timing of
   the same QP in the same step: ``info.solve_time`` (the iterations) and ``info.run_time``
   (solve + the update/KKT refactorisation after new matrix values). Statistics over the
   periods that solved a QP; periods in the standstill force hold (no QP) are listed apart.
2. Offline real-time factor of the full closed loop (plant + controller + recording,
   :func:`drillarm_control.simulate.simulate`) for the 40 s paper scenarios.

Goals: step median <= 100 us and <= 5x OSQP's solve time; RTF >= 20x. Wall-clock numbers
depend on the machine and its load: the 1-minute load average is printed with the table.
Usage: python scripts/bench_control.py [--config pltv_mpc] [--seconds 40]
Prints a markdown table.
"""
from __future__ import annotations

import argparse
import os

import numpy as np
from drillarm_control.configs import make_controller
from drillarm_control.simulate import ReferenceTable, simulate
from drillarm_plant.plant import Plant
from drillarm_plant.scenarios import load_scenario


def step_times(scenario: str, axis: str, config: str, seconds: float) -> dict[str, np.ndarray]:
    """Closed loop of one axis (the simulate() contract) recording the step diagnostics, us."""
    sc = load_scenario(scenario)
    plant = Plant(None, sc)
    n = int(round(min(seconds, sc.duration_s) / plant.period_s))
    ctrl = make_controller(axis, config, period_s=plant.period_s)
    m = plant.measure()[axis]
    ctrl.reset(m.position, m.p1, m.p2)
    table = ReferenceTable(sc.axes[axis], plant.period_ns, n, ctrl.preview)
    currents = dict.fromkeys(plant.axes, 0.0)
    rec: dict[str, list] = {"step": [], "solve": [], "run": [], "hold": []}
    for k in range(n):
        m = plant.measure()[axis]
        currents[axis] = ctrl.step(m.position, m.p1, m.p2, table.at(k))
        d = ctrl.diagnostics
        if d.get("qp_status") == "hold":
            rec["hold"].append(d["solve_time_s"])
        elif "osqp_solve_time_s" in d:
            rec["step"].append(d["solve_time_s"])
            rec["solve"].append(d["osqp_solve_time_s"])
            rec["run"].append(d["osqp_run_time_s"])
        plant.step(currents)
    return {k: np.asarray(v) * 1e6 for k, v in rec.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="pltv_mpc")
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per scenario")
    args = ap.parse_args()
    simulate("step_slew", args.config, duration_s=0.2)          # JIT warm-up (numba cache)
    rows = []
    for sc, axis in (("paper_slew", "slew"), ("paper_pitch", "pitch")):
        st = step_times(sc, axis, args.config, args.seconds)
        res = simulate(sc, args.config, duration_s=args.seconds)
        med = np.median(st["step"])
        rows.append((sc, axis, st["step"].size, med, np.percentile(st["step"], 99), np.median(st["solve"]),
                     np.median(st["run"]), med / max(np.median(st["solve"]), 1e-9),
                     np.median(st["hold"]) if st["hold"].size else float("nan"), st["hold"].size,
                     res.real_time_factor, res.wall_s))
    load = os.getloadavg()[0]
    print(f"controller config: {args.config}, {args.seconds:g} s per scenario, 1 kHz; "
          f"load average (1 min) {load:.2f} on {os.cpu_count()} cores\n")
    print("| scenario | axis | QP steps | step median us | step p99 us | OSQP solve median us "
          "| OSQP run median us | step / OSQP solve | hold steps | hold step median us "
          "| offline RTF | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.1f} | {r[4]:.1f} | {r[5]:.1f} | {r[6]:.1f} "
              f"| {r[7]:.2f}x | {r[9]} | {r[8]:.1f} | {r[10]:.1f}x | {r[11]:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
