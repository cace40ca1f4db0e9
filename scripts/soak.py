#!/usr/bin/env python3
"""Realtime soak of the real graph: memory growth and deadline misses over a long run.

    source scripts/bootstrap.sh
    python scripts/soak.py [--minutes 10] [--controller pltv_mpc] [--out DIR] [--keep-bag]

Runs plant_node, controller_node and recorder_node (the launcher's ``run_graph``, realtime,
1 kHz) on a generated scenario ``soak.yaml`` (written into the output folder): both axes
move back and forth without end (4 s quintic moves, 1 s dwell, slew 0.4 <-> 0.8 rad, pitch
0.04 <-> 0.11 m) under a load step plus a slow sinusoidal load. While it runs, the RSS and
CPU of every node process are sampled (psutil) every ``--sample-s``. Afterwards the bag's
/diagnostics give the timing counters over time (controller deadline misses, skipped samples,
plant late/skipped samples and overruns, recorder gaps).

Prints one JSON summary (also ``<out>/soak_summary.json``): per node RSS after warm-up (first
sample after ``--warmup-s``), at the end, growth in MB and MB per 10 min, peak CPU; per counter
its value at the end and its rate per minute in the first and the second half of the run.
``bounded`` is true when every node grew by less than ``--max-growth-mb`` after warm-up and no
counter's rate in the second half exceeds twice its first-half rate plus one per minute.
Exit code 0 when bounded, 1 otherwise. The bag (about 1.5 GB per 10 min) is deleted unless
``--keep-bag``. Not part of the test suite (it takes the whole machine for the run).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import threading
import time
from pathlib import Path

import psutil
import yaml


def soak_scenario(minutes: float) -> dict:
    dur = minutes * 60.0 + 2.0
    slew, pitch = [], []
    t, up = 1.0, True
    while t + 4.0 < dur:
        slew.append({"t0": round(t, 3), "t1": round(t + 4.0, 3), "to": 0.8 if up else 0.4})
        pitch.append({"t0": round(t, 3), "t1": round(t + 4.0, 3), "to": 0.11 if up else 0.04})
        t += 5.0
        up = not up
    return {
        "name": "soak", "description": f"soak: both axes back and forth for {minutes:g} min",
        "duration_s": dur,
        "axes": {
            "slew": {"initial": 0.4, "moves": slew,
                     "load": [{"kind": "step", "t": 0.5, "amplitude": 1500.0},
                              {"kind": "sine", "t": 0.5, "amplitude": 300.0, "frequency_hz": 0.05}]},
            "pitch": {"initial": 0.04, "moves": pitch,
                      "load": [{"kind": "step", "t": 0.5, "amplitude": 800.0},
                               {"kind": "sine", "t": 0.5, "amplitude": 200.0, "frequency_hz": 0.07}]},
        },
    }


def node_processes() -> dict[str, psutil.Process]:
    out = {}
    for c in psutil.Process().children(recursive=True):
        try:
            cmd = " ".join(c.cmdline())
        except psutil.Error:
            continue
        for name in ("plant_node", "controller_node", "recorder_node"):
            if f"/{name} " in cmd or cmd.endswith(f"/{name}"):
                out[name] = c
    return out


class Sampler(threading.Thread):
    def __init__(self, period_s: float):
        super().__init__(daemon=True)
        self.period_s = period_s
        self.samples: dict[str, list[tuple[float, float, float]]] = {}  # node -> (t, rss MB, cpu %)
        self.stop = threading.Event()
        self.t0 = time.monotonic()

    def run(self) -> None:
        procs: dict[str, psutil.Process] = {}
        while not self.stop.wait(self.period_s):
            for name, p in node_processes().items():
                if name not in procs or procs[name].pid != p.pid:
                    procs[name] = p
                    p.cpu_percent()  # first call primes the counter
                    continue
            for name, p in list(procs.items()):
                try:
                    rss = p.memory_info().rss / 1e6
                    cpu = p.cpu_percent()
                except psutil.Error:
                    procs.pop(name)
                    continue
                self.samples.setdefault(name, []).append((time.monotonic() - self.t0, rss, cpu))


def diag_counters(bag: Path) -> dict[str, list[tuple[float, float]]]:
    """(receive time s since the first, value) of the timing counters on /diagnostics."""
    from drillarm_bringup import analysis
    from drillarm_bringup import bag as baglib
    from drillarm_msgs_py import diagnostics as dg

    timing = ("deadline_misses", "skipped_samples", "late_answers", "stale_events")
    keys = {dg.controller_status("slew"): timing, dg.controller_status("pitch"): timing,
            dg.PLANT_STATUS: ("late_samples", "skipped_samples", "overruns"),
            dg.plant_axis_status("slew"): ("watchdog_trips", "stale_commands"),
            dg.plant_axis_status("pitch"): ("watchdog_trips", "stale_commands"),
            dg.RECORDER_STATUS: ("gaps", "loss_gaps")}
    store = analysis._typestore(baglib.mcap_files(bag))
    out: dict[str, list[tuple[float, float]]] = {}
    t0 = None
    for m in baglib.iter_raw(bag, topics=["/diagnostics"]):
        t0 = m.log_time_ns if t0 is None else t0
        msg = store.deserialize_cdr(m.data, m.type)
        for st in msg.status:
            for k in keys.get(st.name, ()):
                for kv in st.values:
                    if kv.key == k:
                        t = (m.log_time_ns - t0) * 1e-9
                        out.setdefault(f"{st.name}.{k}", []).append((t, float(kv.value)))
    return out


def rate_per_min(series: list[tuple[float, float]], t_a: float, t_b: float) -> float:
    def at(t: float) -> float:
        v = [x for s, x in series if s <= t]
        return v[-1] if v else 0.0
    return (at(t_b) - at(t_a)) / max((t_b - t_a) / 60.0, 1e-9)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    # the shipped default (PSO-tuned): with DAQP and the compiled period its step fits the 1 kHz loop
    ap.add_argument("--controller", default="pltv_mpc")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/soak-<timestamp>)")
    ap.add_argument("--sample-s", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=60.0)
    ap.add_argument("--max-growth-mb", type=float, default=30.0)
    ap.add_argument("--keep-bag", action="store_true")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from drillarm_bringup.launcher import LaunchError, RunSpec, run_graph

    out = args.out or Path("runs") / time.strftime("soak-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    scn = out / "soak.yaml"
    scn.write_text(yaml.safe_dump(soak_scenario(args.minutes), sort_keys=False))
    spec = RunSpec(scenario=str(scn), controller=args.controller, mode="realtime", out_dir=out,
                   progress=False)
    sampler = Sampler(args.sample_s)
    sampler.start()
    t0 = time.monotonic()
    error = None
    try:
        bag = run_graph(spec)
    except LaunchError as exc:
        error = str(exc)
        bag = out / spec.bag_name
    wall = time.monotonic() - t0
    sampler.stop.set()
    sampler.join(5)

    nodes = {}
    bounded = error is None
    for name, s in sorted(sampler.samples.items()):
        warm = [x for x in s if x[0] >= args.warmup_s] or s
        t_a, rss_a, _ = warm[0]
        t_b, rss_b, _ = s[-1]
        growth = rss_b - rss_a
        span_min = max((t_b - t_a) / 60.0, 1e-9)
        nodes[name] = {"rss_after_warmup_MB": round(rss_a, 1), "rss_end_MB": round(rss_b, 1),
                       "rss_max_MB": round(max(x[1] for x in s), 1), "growth_MB": round(growth, 1),
                       "growth_MB_per_10min": round(growth / span_min * 10.0, 2),
                       "cpu_percent_median": round(sorted(x[2] for x in s)[len(s) // 2], 1),
                       "cpu_percent_max": round(max(x[2] for x in s), 1), "samples": len(s)}
        bounded &= growth < args.max_growth_mb
    counters = {}
    bag_bytes = 0
    if bag.exists():
        bag_bytes = sum(p.stat().st_size for p in bag.iterdir())
        try:
            series = diag_counters(bag)
        except Exception as exc:  # noqa: BLE001 - a damaged bag is reported, not raised
            series = {}
            error = (error or "") + f"; diagnostics unreadable: {exc}"
        # the run ends with the plant's last status (after it, a controller without samples goes stale)
        t_plant = max((ser[-1][0] for k, ser in series.items() if k.startswith("plant_node.")), default=None)
        for key, ser in sorted(series.items()):
            if t_plant is not None:
                ser = [x for x in ser if x[0] <= t_plant] or ser[:1]
            t_end = ser[-1][0]
            half = t_end / 2.0
            r1 = rate_per_min(ser, min(args.warmup_s, half / 2), half)
            r2 = rate_per_min(ser, half, t_end)
            counters[key] = {"end": ser[-1][1], "per_min_first_half": round(r1, 2),
                             "per_min_second_half": round(r2, 2)}
            bounded &= r2 <= 2.0 * r1 + 1.0
    summary = {"minutes": args.minutes, "controller": args.controller, "wall_s": round(wall, 1),
               "error": error, "bounded": bool(bounded), "nodes": nodes, "counters": counters,
               "bag_MB": round(bag_bytes / 1e6, 1), "bag": str(bag), "load_average": os.getloadavg(),
               "cpus": os.cpu_count()}
    if not args.keep_bag and bag.exists():
        shutil.rmtree(bag)
        summary["bag"] = "(deleted)"
    text = json.dumps(summary, indent=2)
    (out / "soak_summary.json").write_text(text + "\n")
    print(text)
    return 0 if bounded else 1


if __name__ == "__main__":
    sys.exit(main())
