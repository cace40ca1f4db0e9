"""Age of the first samples a reader gets when it joins a running plant (README "Bags", log times).

    python scripts/late_join_probe.py SECONDS [AXIS]

Subscribes like recorder_node (raw, the contract's QoS with a deep queue, polled every 5 ms)
to one axis's sensor, pressure and ground-truth topics for SECONDS and prints per topic:
receive time - header stamp (``received_timestamp``, what the recorder writes as log time),
source time - header stamp (``source_timestamp``: when the plant's writer sent it) and take
time - header stamp, for the first sample and as the maximum over the first 500. Start it
before a realtime plant starts (matched from the start) and again while the plant runs (a
late joiner): a late joiner's first samples have a small source age but a large receive
age (held back by the reliable reader's in-order delivery until the writer's heartbeat
repairs what was sent during matching). Needs the workspace sourced and a plant on the
same ROS_DOMAIN_ID.
"""
from __future__ import annotations

import struct
import sys
import time


def main(argv: list[str]) -> int:
    import rclpy
    from drillarm_bringup.recorder_node import reader_qos
    from drillarm_msgs_py import qos, topics, types

    seconds = float(argv[0]) if argv else 10.0
    axis = argv[1] if len(argv) > 1 else "slew"
    rclpy.init()
    node = rclpy.create_node("late_join_probe")
    subs = []
    for name in (topics.sensor(axis), topics.pressure(axis), topics.ground_truth(axis)):
        kind = types.kind_of(name)
        sub = node.create_subscription(types.MESSAGE_TYPES[kind], name, lambda _d: None,
                                       reader_qos(qos.for_kind(kind), 10000), raw=True)
        subs.append((name, sub))
    rows: dict[str, list[tuple[int, int, int, int]]] = {name: [] for name, _ in subs}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for name, sub in subs:
            with sub.handle:
                while (got := sub.handle.take_message(sub.msg_type, True)) is not None:
                    data, info = got
                    sec, nsec = struct.unpack_from("<iI" if data[1] else ">iI", data, 4)
                    rows[name].append((sec * 10**9 + nsec, info["source_timestamp"],
                                       info["received_timestamp"], time.time_ns()))
        time.sleep(0.005)
    for name, r in rows.items():
        if not r:
            print(f"{name}: no sample")
            continue
        recv = [(x[2] - x[0]) * 1e-6 for x in r[:500]]
        src = [(x[1] - x[0]) * 1e-6 for x in r[:500]]
        take = [(x[3] - x[0]) * 1e-6 for x in r[:500]]
        print(f"{name}: {len(r)} samples; first: receive age {recv[0]:.2f} ms, source age {src[0]:.2f} ms, "
              f"take age {take[0]:.2f} ms; max over the first 500: receive {max(recv):.2f} ms, source "
              f"{max(src):.2f} ms, take {max(take):.2f} ms")
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
