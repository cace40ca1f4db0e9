#!/usr/bin/env python3
"""Benchmark of the controller core (issue: a control step fast enough for the real machine).

For each configuration (default: the tuned ``pltv_mpc`` and the paper's ``pltv_mpc_paper``),
each QP backend (``mpc.solver``: osqp, daqp) and each 40 s paper scenario (paper_slew,
paper_pitch), one offline closed loop (:func:`drillarm_sim.simulate.simulate`: plant +
controller + recording), run side by side in one process, interleaved by backend:

- control step: wall time of ``EsoMpcController.step`` (perf_counter inside the step, as in
  service) over the periods that solved a QP (periods in the standstill force hold have no QP
  and are counted apart), median and p99; next to it the QP backend's own solve time;
- offline real-time factor of the whole run: simulated time / wall time, and simulated time /
  CPU time of this process (``time.process_time``: a shared machine's waiting is left out).

Goals (tuned set): step median <= 25 us, p99 <= 60 us; RTF >= 60x. Wall-clock numbers depend on
the machine and its load: the 1-minute load average is printed with the table.
Usage: python scripts/bench_control.py [--configs pltv_mpc pltv_mpc_paper] [--solvers osqp daqp]
       [--seconds 40]
Prints a markdown table.
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np
from drillarm_control.configs import load_config
from drillarm_sim.simulate import simulate


def with_solver(config: str, solver: str):
    """The configuration ``config`` with mpc.solver = ``solver`` on every axis."""
    cfg = load_config(config)
    return replace(cfg, axes={a: replace(ac, sections={**ac.sections,
                                                         "mpc": replace(ac.sections["mpc"], solver=solver)})
                              for a, ac in cfg.axes.items()})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["pltv_mpc", "pltv_mpc_paper"])
    ap.add_argument("--solvers", nargs="+", default=["osqp", "daqp"])
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per scenario")
    args = ap.parse_args()
    for s in args.solvers:                                     # JIT warm-up (numba cache), solver imports
        simulate("step_slew", with_solver(args.configs[0], s), duration_s=0.2)
    rows = []
    for config in args.configs:
        for sc, axis in (("paper_slew", "slew"), ("paper_pitch", "pitch")):
            for solver in args.solvers:
                cfg = with_solver(config, solver)
                c0 = time.process_time()
                res = simulate(sc, cfg, duration_s=args.seconds, axes=(axis,))
                cpu = time.process_time() - c0
                tr = res.axes[axis]
                qp = ~tr.holding
                st = tr.solve_time_s[qp] * 1e6
                ost = tr.osqp_solve_time_s[qp] * 1e6
                sim_s = tr.t.size * res.period_s
                rows.append((config, solver, sc, axis, st.size, np.median(st), np.percentile(st, 99),
                             np.median(ost), int(np.sum(tr.holding)), tr.fallbacks, res.real_time_factor,
                             sim_s / cpu, tr.metrics["MEAE"]))
    load = os.getloadavg()[0]
    print(f"{args.seconds:g} s per scenario, 1 kHz; load average (1 min) {load:.2f} on "
          f"{os.cpu_count()} cores\n")
    print("| config | solver | scenario | QP steps | step median us | step p99 us | solver's solve median us "
          "| hold steps | fallbacks | offline RTF (wall) | offline RTF (CPU) | MEAE |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[4]} | {r[5]:.1f} | {r[6]:.1f} | {r[7]:.1f} | {r[8]} | {r[9]} "
              f"| {r[10]:.1f}x | {r[11]:.1f}x | {r[12]:.3e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
