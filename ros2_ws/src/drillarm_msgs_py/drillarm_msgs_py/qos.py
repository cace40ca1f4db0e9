"""QoS profiles of the drillarm graph (imports rclpy; keep topic names in topics.py).

Everything the control loop needs is RELIABLE: in lockstep a lost sample or command would
stall the plant, and the recorder must see every message. Depth bounds memory when a
subscriber lags; 100 periods (100 ms at 1 kHz) absorbs a scheduling hiccup.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOOP_DEPTH = 100

LOOP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOOP_DEPTH,
                  reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
"""Sensor, pressure, valve current, ground truth, reference, estimate."""

CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOOP_DEPTH,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
"""/clock as published by the plant (rclpy's own time source subscribes best effort, which matches)."""

DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOOP_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def for_kind(kind: str) -> QoSProfile:
    """QoS for a topic kind (see types.kind_of)."""
    if kind == "clock":
        return CLOCK
    if kind == "diagnostics":
        return DIAGNOSTICS
    return LOOP
