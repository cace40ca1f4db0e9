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


TRAJECTORY = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
"""Trajectories and goals: reliable, not latched (an old trajectory must not reach a controller that
starts later; the scenario player sends each new subscriber the rest of the scenario, SPEC 4.6)."""

STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Trajectory status: latched, so a caller that subscribes later sees the current status at once."""


def for_kind(kind: str) -> QoSProfile:
    """QoS for a topic kind (see types.kind_of)."""
    if kind == "clock":
        return CLOCK
    if kind == "diagnostics":
        return DIAGNOSTICS
    if kind == "trajectory":
        return TRAJECTORY
    if kind == "trajectory_status":
        return STATUS
    return LOOP


WRITER_DEPTH = 5000
"""History depth of the nodes' publishers of periodic topics (messages)."""


def writer_qos(profile: QoSProfile) -> QoSProfile:
    """``profile`` with a writer history of at least WRITER_DEPTH (depth plays no part in matching).

    A reliable KEEP_LAST writer can only resend a lost sample while it still holds it, and
    Fast DDS repairs on its heartbeat (period 3 s by default): a reader whose process got no
    CPU for a moment (the recorder on a loaded machine) loses samples for good when the
    history holds less than that. 5000 samples is 3.8 s of a lockstep run at 1300 periods/s.
    Readers keep the contract depth (a slow controller must not work through a backlog)."""
    return QoSProfile(history=profile.history, depth=max(profile.depth, WRITER_DEPTH),
                      reliability=profile.reliability, durability=profile.durability,
                      deadline=profile.deadline, lifespan=profile.lifespan, liveliness=profile.liveliness,
                      liveliness_lease_duration=profile.liveliness_lease_duration,
                      avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)
