#!/usr/bin/env python3
"""Benchmark of the controller core (brief, speed goals).

1. One control step of ESO + LTV-MPC (ESO update, linearise, ZOH, build the QP, OSQP
   update + warm-started solve, dead-zone compensation), measured with perf_counter
   inside ``EsoMpcController.step`` in a closed loop on the real plant, in the *same* run
   as OSQP's own timing of the same QP (``info.solve_time`` and ``info.run_time``, which
   includes OSQP's update/setup share). Median and p99 over the run.
2. Offline real-time factor of the full closed loop (plant + controller + recording) for the
   40 s paper scenarios.

Goals: step median <= 100 us and <= 5x OSQP's solve time; RTF >= 20x.
Usage: python scripts/bench_control.py [--config pltv_mpc] [--seconds 40]
Prints a markdown table.
"""
from __future__ import annotations

import argparse

import numpy as np
from drillarm_control.simulate import simulate


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="pltv_mpc")
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per scenario")
    args = ap.parse_args()
    simulate("step_slew", args.config, duration_s=0.2)          # JIT warm-up (numba cache)
    rows = []
    for sc, axis in (("paper_slew", "slew"), ("paper_pitch", "pitch")):
        res = simulate(sc, args.config, duration_s=args.seconds)
        tr = res.axes[axis]
        st = tr.solve_time_s * 1e6
        os_ = tr.osqp_solve_time_s * 1e6
        rows.append((sc, axis, np.median(st), np.percentile(st, 99), np.median(os_), np.percentile(os_, 99),
                     np.median(st) / max(np.median(os_), 1e-9), res.real_time_factor, res.wall_s))
    print(f"controller config: {args.config}, {args.seconds:g} s per scenario, 1 kHz\n")
    print("| scenario | axis | step median us | step p99 us | OSQP solve median us | OSQP solve p99 us | "
          "step / OSQP (median) | offline RTF | wall s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.1f} | {r[3]:.1f} | {r[4]:.1f} | {r[5]:.1f} | {r[6]:.2f}x | "
              f"{r[7]:.1f}x | {r[8]:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
