#!/usr/bin/env python3
"""Benchmark the process layouts side by side: the default ``./run.sh`` job per layout.

    python scripts/bench_layouts.py [--reps N] [--layouts composed,processes] [--out DIR] [-- launcher args]

Runs ``python -m drillarm_bringup.launcher --layout L`` (default scenarios, lockstep, with the
analysis, as ``./run.sh`` does) for every layout in turn, ``--reps`` rounds interleaved (so a
change in the machine's load hits every layout alike), and prints the real-time factor per
scenario (the launcher's own figure: simulated time / wall time of ``run_graph``, start-up
included), the wall time of the whole job and its CPU time (user + sys of the launcher and
every node process, analysis included: on a shared machine the CPU time moves less with the
load than the wall time), medians over the rounds. Run it after
``source scripts/bootstrap.sh``; set ROS_DOMAIN_ID to a free domain.
"""
from __future__ import annotations

import argparse
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

LINE = re.compile(r"\[launch\] (\S+): ([0-9.]+) s simulated in ([0-9.]+) s wall "
                  r"\(real-time factor ([0-9.]+)x\)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--layouts", default="composed,processes")
    ap.add_argument("--out", type=Path, default=Path("runs") / time.strftime("bench-layouts-%Y%m%d-%H%M%S"))
    ap.add_argument("rest", nargs="*", help="more launcher arguments (after --)")
    args = ap.parse_args(argv)
    layouts = args.layouts.split(",")
    rtf: dict[tuple[str, str], list[float]] = {}
    job: dict[str, list[float]] = {}
    cpu: dict[str, list[float]] = {}
    for rep in range(args.reps):
        for layout in layouts:
            out = args.out / f"{layout}_{rep}"
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.monotonic()
            p = subprocess.run([sys.executable, "-m", "drillarm_bringup.launcher", "--layout", layout,
                                "--out", str(out), "--no-progress", *args.rest],
                               capture_output=True, text=True)
            wall = time.monotonic() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # waited-for descendants: the nodes too
            cpu.setdefault(layout, []).append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
            if p.returncode != 0:
                print(p.stdout[-3000:], p.stderr[-3000:], sep="\n", file=sys.stderr)
                return p.returncode
            job.setdefault(layout, []).append(wall)
            for m in LINE.finditer(p.stdout):
                rtf.setdefault((layout, m.group(1)), []).append(float(m.group(4)))
            print(f"round {rep + 1}, {layout}: job {wall:.1f} s wall, {cpu[layout][-1]:.1f} s CPU; "
                  + ", ".join(f"{m.group(1)} {m.group(4)}x" for m in LINE.finditer(p.stdout)), flush=True)
    scenarios = sorted({s for _, s in rtf})
    print(f"\nmedians over {args.reps} round(s)")
    print("| layout | " + " | ".join(f"RTF {s}" for s in scenarios) + " | job wall (s) | job CPU (s) |")
    print("|---|" + "---|" * (len(scenarios) + 2))
    for layout in layouts:
        cells = [f"{statistics.median(rtf[(layout, s)]):.2f}x" for s in scenarios]
        print(f"| {layout} | " + " | ".join(cells) + f" | {statistics.median(job[layout]):.1f} "
              f"| {statistics.median(cpu[layout]):.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
