#!/usr/bin/env python3
"""Benchmark the plant: cost per simulated control period (1 ms) per axis, real-time factor.

Prints a markdown table. Each figure is the median of ``--repeats`` runs of ``--periods``
periods after a warm-up (numba compiled or loaded from its cache first):
- kernel: the numba RK4 period integration alone (``_kernels.advance``);
- Plant.step: one axis's plant, step() only;
- step+measure+truth: what a lockstep node does per period;
- pure Python: the same kernel with numba disabled (NUMBA_DISABLE_JIT=1, subprocess,
  fewer periods), i.e. what the plant would cost without numba;
- compile: first import + first period in a fresh process, with an empty numba cache
  (cold) and with the cache filled (warm).
Usage: python scripts/bench_plant.py [--periods 20000] [--repeats 5]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from drillarm_plant.plant import Plant
from drillarm_plant.scenarios import AxisScenario, Scenario
mode, n = sys.argv[1], int(sys.argv[2])
out = {}
for axis, x0 in (("slew", 1.0), ("pitch", 0.09)):
    p = Plant(None, Scenario("b", "", 1e3, {axis: AxisScenario(x0)}))
    ax = p.axis(axis)
    ax.advance(0.004, ax.load_offset, ax.load_offset)
    if mode == "first":
        continue
    t = time.perf_counter()
    for k in range(n):
        ax.advance(0.006 if (k // 500) % 2 else -0.006, ax.load_offset, ax.load_offset)
    out[axis] = (time.perf_counter() - t) / n
out["first"] = time.perf_counter() - t0
print(json.dumps(out))
"""


def child(mode: str, n: int, env_extra: dict[str, str]) -> dict:
    env = dict(os.environ, **env_extra)
    r = subprocess.run([sys.executable, "-c", CHILD, mode, str(n)], env=env, capture_output=True, text=True,
                       check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def median_time(fn, periods: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn(periods)
        times.append((time.perf_counter() - t) / periods)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--periods", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--python-periods", type=int, default=200)
    args = ap.parse_args()

    from drillarm_plant.plant import Plant
    from drillarm_plant.scenarios import AxisScenario, Scenario

    def current(k: int) -> float:  # back and forth, through stick-slip
        return 0.006 if (k // 500) % 2 else -0.006

    rows = []
    for axis, x0 in (("slew", 1.0), ("pitch", 0.09)):
        sc = Scenario("bench", "", 1e4, {axis: AxisScenario(x0)})
        plant = Plant(None, sc)
        ax = plant.axis(axis)

        def kernel(n, ax=ax):
            for k in range(n):
                ax.advance(current(k), ax.load_offset, ax.load_offset)

        def step(n, plant=plant, axis=axis):
            for k in range(n):
                plant.step({axis: current(k)})

        def node_like(n, plant=plant, axis=axis):
            for k in range(n):
                plant.measure()
                plant.truth()
                plant.step({axis: current(k)})

        kernel(200)
        step(200)
        rows.append((axis, ax.substeps, median_time(kernel, args.periods, args.repeats),
                     median_time(step, args.periods, args.repeats),
                     median_time(node_like, args.periods, args.repeats)))

    both = Plant(None, "bolt_pattern", seed=1)

    def both_fn(n):
        for k in range(n):
            both.measure()
            both.truth()
            u = current(k)
            both.step({"slew": u, "pitch": u})

    both_fn(200)
    t_both = median_time(both_fn, min(args.periods, 30000), args.repeats)

    py = child("run", args.python_periods, {"NUMBA_DISABLE_JIT": "1"})
    with tempfile.TemporaryDirectory() as cache:
        cold = child("first", 0, {"NUMBA_CACHE_DIR": cache})["first"]
        warm = child("first", 0, {"NUMBA_CACHE_DIR": cache})["first"]

    us = 1e6
    print(f"Plant cost per simulated 1 ms period (median of {args.repeats} x {args.periods} periods, "
          f"{os.cpu_count()} CPUs, numba, no fastmath)\n")
    print("| axis | RK4 sub-steps | kernel (numba) | Plant.step | step+measure+truth | pure Python kernel |")
    print("|---|---|---|---|---|---|")
    for axis, nsub, k, s, m in rows:
        print(f"| {axis} | {nsub} | {k * us:.2f} us | {s * us:.2f} us | {m * us:.2f} us "
              f"| {py[axis] * us:.0f} us |")
    print(f"\nBoth axes (bolt_pattern, noisy sensors), step+measure+truth: {t_both * us:.2f} us per period, "
          f"plant-only real-time factor {1e-3 / t_both:.0f}x.")
    print(f"Pure-Python kernel (NUMBA_DISABLE_JIT=1) is {py['slew'] / rows[0][2]:.0f}x (slew) and "
          f"{py['pitch'] / rows[1][2]:.0f}x (pitch) slower than the numba kernel.")
    print(f"First import + first period: {cold:.2f} s with an empty numba cache (compile), "
          f"{warm:.2f} s with the cache filled.")


if __name__ == "__main__":
    main()
