"""Does a SIGKILLed reader stall its writer? (README, Known limitations: the recorder-kill stall)

    source scripts/bootstrap.sh
    ROS_DOMAIN_ID=19 python scripts/kill_probe.py [--seconds 30] [--stop-s 2]
    RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS ROS_DOMAIN_ID=19 python scripts/kill_probe.py

A writer in this process publishes ``--topics`` JointState topics at 1 kHz with the loop QoS
(drillarm_msgs_py.qos.LOOP, RELIABLE KEEP_LAST 100). A reader process subscribes to them; after
``--kill-at`` s it is SIGSTOPped for ``--stop-s`` s (so its queues fill, as a stalled process's
do) and then SIGKILLed. Printed once a second: the reader count the writer sees, the longest
``publish`` call and the longest gap between loop iterations, ms; a second reader that stays
healthy prints the longest gap between the messages it gets. The loop runs on the wall clock
with normal scheduling, so on a loaded machine the gaps include the scheduler's.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

READER = """
import sys, time, rclpy
from drillarm_msgs_py import qos
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node("kill_probe_reader")
st = {"prev": None, "gap": 0.0, "last": time.monotonic()}
def got(_m):
    now = time.monotonic()
    if st["prev"] is not None:
        st["gap"] = max(st["gap"], now - st["prev"])
    st["prev"] = now
    if sys.argv[2] == "report" and now - st["last"] >= 1.0:
        print(f"    healthy reader: longest gap between messages {st['gap'] * 1e3:7.1f} ms", flush=True)
        st["gap"], st["last"] = 0.0, now
subs = [n.create_subscription(JointState, f"/kill_probe/t{i}", got, qos.LOOP)
        for i in range(int(sys.argv[1]))]
rclpy.spin(n)
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="how long the writer runs, s")
    ap.add_argument("--topics", type=int, default=4, help="topics published at 1 kHz each")
    ap.add_argument("--kill-at", type=float, default=8.0, help="when the reader is stopped, s")
    ap.add_argument("--stop-s", type=float, default=2.0, help="SIGSTOP this long before the SIGKILL, s")
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from drillarm_msgs_py import qos
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("kill_probe_writer")
    pubs = [node.create_publisher(JointState, f"/kill_probe/t{i}", qos.LOOP) for i in range(args.topics)]
    reader = subprocess.Popen([sys.executable, "-c", READER, str(args.topics), "quiet"])
    healthy = subprocess.Popen([sys.executable, "-c", READER, str(args.topics), "report"])
    msg = JointState(name=["slew"], position=[0.0])
    start = last = prev = time.monotonic()
    worst = gap = 0.0
    phase = "running"
    try:
        while (now := time.monotonic()) - start < args.seconds:
            gap, prev = max(gap, now - prev), now
            if phase == "running" and now - start >= args.kill_at:
                reader.send_signal(signal.SIGSTOP)
                phase = "stopped"
            elif phase == "stopped" and now - start >= args.kill_at + args.stop_s:
                reader.kill()
                phase = "killed"
            for p in pubs:
                t0 = time.perf_counter()
                p.publish(msg)
                worst = max(worst, time.perf_counter() - t0)
            rclpy.spin_once(node, timeout_sec=0)
            if now - last >= 1.0:
                seen = pubs[0].get_subscription_count()
                print(f"t={now - start:5.1f} s reader {phase:8s} readers seen {seen} "
                      f"max publish {worst * 1e3:7.2f} ms  max loop gap {gap * 1e3:7.1f} ms", flush=True)
                worst = gap = 0.0
                last = now
            time.sleep(0.001)
    finally:
        for r in (reader, healthy):
            if r.poll() is None:
                r.kill()
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
