#!/usr/bin/env python3
"""Throughput of recorder_node: messages/s it records without a drop.

    source scripts/bootstrap.sh && python scripts/bench_recorder.py [--rates 500,1000,2000] [--duration 3]

For every rate (control periods per second; one period = one message on each of the 13
topics of a two-axis run, exactly what the graph publishes per period, /diagnostics aside) a
fresh ``recorder_node`` process records while a publisher *process* publishes pre-serialized
CDR messages (raw publish, stamps patched per period) paced against the wall clock. Then the
recorder gets SIGINT; received counts come from the bag's metadata.yaml, gaps from the
recorder's own report. "Drops" = sent - recorded. The recorder's CPU share (psutil) is shown.

The recorder polls its reader queues (recorder_node); the publisher is raw and cheap, but both share the
machine's cores with everything else running, so the figure is for this machine and load.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

AXES = ("slew", "pitch")


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    return env


def _templates() -> dict[str, bytes]:
    """Clean CDR bytes per topic (rosbags' serializer: rclpy's serialize_message pads with junk)."""
    import numpy as np
    from drillarm_msgs_py import topics, types
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    stamp = T["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="")
    empty = np.array([], dtype=np.float64)

    def js(names, pos, vel=None, eff=None):
        return T["sensor_msgs/msg/JointState"](
            header=hdr, name=list(names), position=np.array(pos, dtype=np.float64),
            velocity=np.array(vel, dtype=np.float64) if vel is not None else empty,
            effort=np.array(eff, dtype=np.float64) if eff is not None else empty)

    out: dict[str, bytes] = {}
    for t in topics.all_topics(AXES):
        kind = types.kind_of(t)
        if kind == "diagnostics":
            continue
        if kind == "clock":
            msg = T["rosgraph_msgs/msg/Clock"](clock=stamp)
        elif kind == "ground_truth":
            msg = js(types.GROUND_TRUTH_FIELDS, [0.1] * len(types.GROUND_TRUTH_FIELDS))
        elif kind == "estimate":
            msg = js(types.ESTIMATE_FIELDS, [0.1] * 4)
        elif kind == "pressure":
            msg = js(types.PRESSURE_FIELDS, [1e6, 2e6])
        elif kind == "valve_current":
            msg = js(["j"], [], eff=[0.001])
        elif kind == "reference":
            msg = js(["j"], [0.5], vel=[0.0])
        else:
            msg = js(["j"], [0.5])
        out[t] = bytes(ts.serialize_cdr(msg, types.TYPE_NAMES[kind]))
    return out


def publisher(domain: int, rate: float, duration: float) -> None:
    """Publish ``rate`` periods/s for ``duration`` s; prints the sent counts as JSON."""
    import rclpy
    from drillarm_msgs_py import qos, types

    rclpy.init(domain_id=domain)
    node = rclpy.create_node("bench_publisher")
    tmpl = _templates()
    pubs = {t: node.create_publisher(types.MESSAGE_TYPES[types.kind_of(t)], t, qos.for_kind(types.kind_of(t)))
            for t in tmpl}
    deadline = time.monotonic() + 20
    while not all(p.get_subscription_count() for p in pubs.values()):
        if time.monotonic() > deadline:
            raise SystemExit("recorder not matched")
        time.sleep(0.05)
    time.sleep(0.5)
    bufs = {t: bytearray(b) for t, b in tmpl.items()}
    items = [(pubs[t].publish, bufs[t]) for t in tmpl]
    pack = struct.Struct("<iI").pack_into
    n = int(rate * duration)
    t0 = time.monotonic()
    for k in range(n):
        ns = k * 1_000_000
        sec, nsec = divmod(ns, 1_000_000_000)
        for pub, buf in items:
            pack(buf, 4, sec, nsec)
            pub(bytes(buf))
        lag = t0 + (k + 1) / rate - time.monotonic()
        if lag > 0.0005:
            time.sleep(lag)
    elapsed = time.monotonic() - t0
    print(json.dumps({"sent_per_topic": n, "topics": len(items), "elapsed_s": elapsed}), flush=True)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.shutdown()


def run_rate(rate: float, duration: float, domain: int, out_dir: Path) -> dict:
    import psutil
    from drillarm_bringup.bag import read_metadata
    from drillarm_bringup.graph import executable, ros_args

    name = f"bench_{int(rate)}"
    log_path = out_dir / f"{name}.log"
    cmd = [str(executable("drillarm_bringup", "recorder_node")),
           *ros_args({"out_dir": str(out_dir), "name": name, "axes": list(AXES)})]
    with open(log_path, "w") as log:
        rec = subprocess.Popen(cmd, env=_env(domain), stdout=log, stderr=subprocess.STDOUT)
        ps = psutil.Process(rec.pid)
        time.sleep(1.0)
        cpu0 = ps.cpu_times()
        w0 = time.monotonic()
        pub = subprocess.run([sys.executable, __file__, "--publisher", "--rate", str(rate),
                              "--duration", str(duration), "--domain", str(domain)],
                             env=_env(domain), capture_output=True, text=True, timeout=duration + 120)
        time.sleep(1.0)
        cpu1 = ps.cpu_times()
        w1 = time.monotonic()
        rec.send_signal(signal.SIGINT)
        rec.wait(60)
    if pub.returncode != 0:
        raise RuntimeError(f"publisher failed: {pub.stderr[-2000:]}")
    sent = json.loads(pub.stdout.strip().splitlines()[-1])
    info = read_metadata(out_dir / name)
    rec_counts = [x["message_count"] for x in info["topics_with_message_count"]
                  if x["topic_metadata"]["name"] != "/diagnostics"]
    total_sent = sent["sent_per_topic"] * sent["topics"]
    got = sum(rec_counts)
    cpu_s = cpu1.user + cpu1.system - cpu0.user - cpu0.system
    cpu = cpu_s / (w1 - w0)
    return {"rate_periods_per_s": rate, "msgs_per_s_offered": total_sent / sent["elapsed_s"],
            "sent": total_sent, "recorded": got, "dropped": total_sent - got,
            "publisher_elapsed_s": sent["elapsed_s"], "recorder_cpu": cpu,
            "recorder_cpu_us_per_msg": 1e6 * cpu_s / max(got, 1),
            "gaps_reported": "GAPS" in log_path.read_text()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rates", default="500,1000,2000,3000,4000",
                    help="control periods per second to try (13 messages each)")
    ap.add_argument("--duration", type=float, default=3.0, help="s of publishing per rate")
    ap.add_argument("--domain", type=int, default=24, help="ROS_DOMAIN_ID")
    ap.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--rate", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publisher:
        publisher(args.domain, args.rate, args.duration)
        return
    best = 0.0
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        print(f"{'periods/s':>9s} {'msgs/s offered':>14s} {'sent':>8s} {'recorded':>8s} {'dropped':>7s} "
              f"{'rec CPU us/msg':>14s}", flush=True)
        for rate in (float(r) for r in args.rates.split(",")):
            r = run_rate(rate, args.duration, args.domain, Path(tmp))
            print(f"{rate:9.0f} {r['msgs_per_s_offered']:14.0f} {r['sent']:8d} {r['recorded']:8d} "
                  f"{r['dropped']:7d} {r['recorder_cpu_us_per_msg']:14.1f}", flush=True)
            if r["dropped"] == 0:
                best = max(best, r["msgs_per_s_offered"])
    print(f"highest rate recorded without a drop: {best:.0f} messages/s "
          f"(a 2-axis 1 kHz run needs ~13000 messages/s in realtime)")


if __name__ == "__main__":
    main()
