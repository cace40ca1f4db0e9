#!/usr/bin/env python3
"""The transport floor of a 1 kHz loop between two processes over DDS (issue: realtime loop).

    source scripts/bootstrap.sh
    python scripts/bench_rt_floor.py [--seconds 20] [--variant NAME ...] [--json FILE]

A trivial loop with the graph's QoS (drillarm_msgs_py.qos.LOOP, the nodes' writer history) and
message type (sensor_msgs/JointState): process ``ping`` publishes a sample every 1 ms on a
wall-clock timer, process ``pong`` answers each sample the moment it arrives, with no computation;
``ping`` measures the latency from the sample's stamp (system time at publication) to the answer's
arrival. That is what no controller in a separate process can beat: the plant-to-controller-to-plant
round trip with a zero-cost control step. Variants (each a fresh pair of processes, one after the
other in the same sitting):

| variant | executor | real-time settings (drillarm_msgs_py.realtime) |
|---|---|---|
| events | EventsExecutor | none |
| single | SingleThreadedExecutor | none |
| events_rt | EventsExecutor | SCHED_FIFO 50, mlockall, GC frozen (the nodes' defaults in realtime) |
| events_rt_pinned | EventsExecutor | the same, ping on CPU 0 and pong on CPU 1 |

Per variant: latency median / p99 / max (ms), the share of answers later than one period (a
deadline miss of the graph's loop), ticks of ``ping``'s timer later than half a period on the
absolute 1 ms grid (a skipped period counts once). Medians and shares are the figures to compare:
run it on a quiet machine, and again with ``stress-ng --cpu 1`` running, and compare within one
sitting. Not part of the test suite.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

VARIANTS = {
    "events": {"executor": "events", "rt": False, "cpus": (None, None)},
    "single": {"executor": "single", "rt": False, "cpus": (None, None)},
    "events_rt": {"executor": "events", "rt": True, "cpus": (None, None)},
    "events_rt_pinned": {"executor": "events", "rt": True, "cpus": (0, 1)},
}
PERIOD_S = 1e-3
PING, PONG = "/drillarm_rt_floor/ping", "/drillarm_rt_floor/pong"


def _role(role: str, executor: str, rt: bool, cpu: int | None, seconds: float, out: str) -> int:
    import rclpy
    from drillarm_msgs_py import qos, realtime
    from drillarm_msgs_py.types import MESSAGE_TYPES
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    rclpy.init()
    node = Node(f"rt_floor_{role}")
    jt = MESSAGE_TYPES["sensor"]
    wq = qos.writer_qos(qos.LOOP)
    n_max = int(seconds / PERIOD_S) + 1000
    lat = np.full(n_max, np.nan)
    late_ticks = [0, 0]
    if role == "pong":
        pub = node.create_publisher(jt, PONG, wq)
        ans = jt()
        ans.position = [0.0]

        def on_ping(m):
            ans.header.stamp = m.header.stamp
            ans.position[0] = m.position[0]
            pub.publish(ans)
        node.create_subscription(jt, PING, on_ping, qos.LOOP)
    else:
        pub = node.create_publisher(jt, PING, wq)
        msg = jt()
        msg.position = [0.0]
        state = {"k": 0, "t0": None}

        def on_pong(m):
            k = int(m.position[0])
            if 0 <= k < n_max:
                lat[k] = time.time_ns() - (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)

        def tick():
            now = time.monotonic()
            if state["t0"] is None:
                state["t0"] = now
            k = state["k"]
            late_ticks[0] += 1
            # lateness against the absolute 1 ms grid (rcl skips the calls of missed periods)
            if (now - state["t0"]) % PERIOD_S > 0.5 * PERIOD_S:
                late_ticks[1] += 1
            ns = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            msg.position[0] = float(k)
            pub.publish(msg)
            state["k"] = k + 1
        sub = node.create_subscription(jt, PONG, on_pong, qos.LOOP)
    rep = realtime.apply(realtime.RealtimeSettings(priority=50 if rt else 0, lock_memory=rt, freeze_gc=rt,
                                                   cpus=() if cpu is None else (cpu,)))
    for w in rep.warnings:
        print(f"[{role}] {w}", file=sys.stderr)
    ex = EventsExecutor() if executor == "events" else SingleThreadedExecutor()
    ex.add_node(node)
    from rclpy.task import Future

    never = Future()
    if role == "ping":  # wait for the pong's subscription and publisher to match, then run
        end = time.monotonic() + 30.0
        while time.monotonic() < end and (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1):
            ex.spin_until_future_complete(never, timeout_sec=0.05)
        ex.spin_until_future_complete(never, timeout_sec=1.0)  # the other direction matches too
        node.create_timer(PERIOD_S, tick)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_until_future_complete(never, timeout_sec=0.1)
        ex.spin_until_future_complete(never, timeout_sec=0.2)  # the last answers
        n = state["k"]
        Path(out).write_text(json.dumps({"lat_ns": [None if np.isnan(x) else int(x) for x in lat[:n]],
                                         "ticks": late_ticks[0], "late_ticks": late_ticks[1],
                                         "applied": rep.summary()}))
    else:
        end = time.monotonic() + seconds + 40.0
        while time.monotonic() < end and not Path(out).exists():
            ex.spin_until_future_complete(never, timeout_sec=0.1)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return 0


def run_variant(name: str, seconds: float, tmp: Path) -> dict:
    v = VARIANTS[name]
    out = tmp / f"{name}.json"
    out.unlink(missing_ok=True)
    cmd = [sys.executable, __file__, "--role"]
    common = ["--executor", v["executor"], "--seconds", str(seconds), "--out", str(out)]
    common += ["--rt"] if v["rt"] else []
    procs = []
    for role, cpu in (("pong", v["cpus"][1]), ("ping", v["cpus"][0])):
        pin = ["--cpu", str(cpu)] if cpu is not None else []
        procs.append(subprocess.Popen(cmd + [role, *common, *pin]))
    for p in procs:
        p.wait(timeout=seconds + 90)
    d = json.loads(out.read_text())
    lat = np.array([x for x in d["lat_ns"] if x is not None], dtype=float) * 1e-6
    n = len(d["lat_ns"])
    lost = n - lat.size
    return {"variant": name, "applied": d["applied"], "samples": n, "unanswered": lost,
            "latency_median_ms": float(np.median(lat)), "latency_p99_ms": float(np.percentile(lat, 99)),
            "latency_max_ms": float(lat.max()),
            "answers_later_than_1ms": float((np.count_nonzero(lat > 1.0) + lost) / n),
            "late_ticks": d["late_ticks"] / max(d["ticks"], 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--variant", nargs="+", choices=sorted(VARIANTS), default=list(VARIANTS))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--role", choices=("ping", "pong"), help=argparse.SUPPRESS)
    ap.add_argument("--executor", default="events", help=argparse.SUPPRESS)
    ap.add_argument("--rt", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--cpu", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default="", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role:
        return _role(a.role, a.executor, a.rt, a.cpu, a.seconds, a.out)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"drillarm_rt_floor_{os.getpid()}"
    tmp.mkdir(parents=True, exist_ok=True)
    rows = [run_variant(v, a.seconds, tmp) for v in a.variant]
    print("| variant | settings | latency median / p99 / max (ms) | answers > 1 ms | late ticks |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['applied']} | {r['latency_median_ms']:.3f} / "
              f"{r['latency_p99_ms']:.3f} / {r['latency_max_ms']:.2f} | "
              f"{100 * r['answers_later_than_1ms']:.2f} % | "
              f"{100 * r['late_ticks']:.2f} % |")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
