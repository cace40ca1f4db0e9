#!/usr/bin/env python3
"""Realtime runs of the real graph side by side: the loop design before and after, per layout.

    source scripts/bootstrap.sh
    python scripts/bench_realtime.py [--scenario paper_slew bolt_pattern ...] [--variant NAME ...]
                                     [--controller pltv_mpc] [--seconds 40] [--out DIR] [--json FILE]

Each run is the launcher's ``run_graph`` in realtime at 1 kHz (plant, controller, recorder),
scored by ``analysis.score_run``. Variants (SPEC 9.1):

| variant | layout | controller trigger | real-time settings |
|---|---|---|---|
| before | processes | timer (phase-aligned) | none (normal scheduling, GC on) on every node |
| arrival | processes | arrival | none |
| arrival_rt | processes | arrival | the defaults: SCHED_FIFO 50 (plant, controller) / 20 (recorder), |
| | | | mlockall, GC frozen |
| composed_rt | composed_control (plant + controller in one process, the in-process link) | arrival | |
| | | | the defaults |
| composed_rt_busy | the same | arrival | the defaults and ``realtime.busy_wait_s`` = BUSY_WAIT_S |
| composed_rt_dds | the same with ``--no-local-link`` (the loop over DDS) | arrival | the defaults |

Per run and axis: MEAE, command latency (the plant's receipt of the command minus the due time
of the sample it answers, from the plant's /diagnostics; and the recorder's receipt minus the
stamp, which adds the hop to the recorder: median / p99), controller deadline misses (samples
not answered within one period of their arrival, skipped ones included) of the samples, plant
overruns. Medians of several runs, and variants compared within one sitting, are what to read;
run it quiet and with ``stress-ng --cpu 1``. Not part of the test suite.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from drillarm_bringup.analysis import load_run, score_run
from drillarm_bringup.launcher import RunSpec, run_graph

BUSY_WAIT_S = float(os.environ.get("DRILLARM_BENCH_BUSY_S", "0.0006"))
"""composed_rt_busy: realtime.busy_wait_s of the plant (and the recorder, where it does nothing)."""
NO_RT = {"realtime.priority": 0, "realtime.lock_memory": False, "realtime.freeze_gc": False}
VARIANTS = {
    "before": {"layout": "processes", "controller": {"realtime_trigger": "timer", **NO_RT},
               "nodes": NO_RT},
    "arrival": {"layout": "processes", "controller": {"realtime_trigger": "arrival", **NO_RT},
                "nodes": NO_RT},
    "arrival_rt": {"layout": "processes", "controller": {"realtime_trigger": "arrival"}, "nodes": {}},
    "composed_rt": {"layout": "composed_control", "controller": {"realtime_trigger": "arrival"}, "nodes": {}},
    "composed_rt_busy": {"layout": "composed_control", "controller": {"realtime_trigger": "arrival"},
                         "nodes": {"realtime.busy_wait_s": BUSY_WAIT_S}},
    "composed_rt_dds": {"layout": "composed_control", "controller": {"realtime_trigger": "arrival"},
                        "nodes": {}, "compose_args": ["--no-local-link"]},
}


def run_one(scenario: str, variant: str, controller: str, seconds: float, out: Path) -> dict:
    v = VARIANTS[variant]
    spec = RunSpec(scenario=scenario, controller=controller, mode="realtime", out_dir=out / variant,
                   progress=False, layout=v["layout"], controller_params=dict(v["controller"]),
                   plant_params={**v["nodes"], **({"duration_s": seconds} if seconds else {})},
                   recorder_params=dict(v["nodes"]), compose_args=list(v.get("compose_args", [])))
    bag = run_graph(spec)
    run = load_run(bag)
    s = score_run(run)
    row = {"scenario": scenario, "variant": variant, "axes": {}}
    timing = s["timing"]
    row["plant_overruns"] = timing.get("plant", {}).get("overruns")
    nan = float("nan")
    for a, m in s["axes"].items():
        lat, tim = s["latency"].get(a, {}), timing.get(a, {})
        row["axes"][a] = {"MEAE": m["MEAE"],
                          "latency_median_ms": lat.get("command_latency_median_s", nan) * 1e3,
                          "latency_p99_ms": lat.get("command_latency_p99_s", nan) * 1e3,
                          "plant_latency_median_ms": (tim.get("command_latency_p50_s") or nan) * 1e3,
                          "plant_latency_p99_ms": (tim.get("command_latency_p99_s") or nan) * 1e3,
                          "deadline_misses": tim.get("deadline_misses"), "steps": tim.get("steps")}
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", nargs="+", default=["paper_slew", "paper_pitch", "bolt_pattern"])
    ap.add_argument("--variant", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    ap.add_argument("--controller", default="pltv_mpc")
    ap.add_argument("--seconds", type=float, default=0.0, help="run length, s (0: the scenario's)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = a.out or Path(tempfile.mkdtemp(prefix="drillarm_bench_rt_"))
    rows = []
    for scn in a.scenario:  # variants interleaved per scenario: the load of the sitting hits all alike
        for v in a.variant:
            rows.append(run_one(scn, v, a.controller, a.seconds, out))
            print(json.dumps(rows[-1]), flush=True)
    print("| scenario | variant | axis | MEAE | command latency at the plant median / p99 (ms) "
          "| at the recorder median / p99 (ms) | deadline misses | plant overruns |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        for ax, m in r["axes"].items():
            dm = m["deadline_misses"]
            ok = dm is not None and m["steps"]
            frac = f"{dm:.0f} of {m['steps']:.0f} ({100 * dm / m['steps']:.2f} %)" if ok else "-"
            print(f"| {r['scenario']} | {r['variant']} | {ax} | {m['MEAE']:.3g} | "
                  f"{m['plant_latency_median_ms']:.3f} / {m['plant_latency_p99_ms']:.3f} | "
                  f"{m['latency_median_ms']:.3f} / {m['latency_p99_ms']:.3f} | {frac} "
                  f"| {r['plant_overruns']} |")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
