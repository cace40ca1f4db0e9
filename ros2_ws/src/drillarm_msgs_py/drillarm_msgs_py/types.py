"""Which common_interfaces type carries each topic, and the field mapping (SPEC section 8).

One table, used by every node, the recorder and the bag analysis. Importing this module
imports the message classes but not rclpy.

| topic | type | fields (SI units) |
|---|---|---|
| ``/drillarm/<axis>/sensor`` | ``sensor_msgs/msg/JointState`` | ``name=[joint]``, ``position=[measured position]`` (rad or m) |
| ``/drillarm/<axis>/pressure`` | ``sensor_msgs/msg/JointState`` | ``name=["p1","p2"]``, ``position=[p1, p2]`` (Pa) |
| ``/drillarm/<axis>/valve_current`` | ``sensor_msgs/msg/JointState`` | ``name=[joint]``, ``effort=[current]`` (A); ``header.stamp`` = stamp of the sample it answers |
| ``/drillarm/<axis>/ground_truth`` | ``sensor_msgs/msg/JointState`` | named vector: ``name=GROUND_TRUTH_FIELDS``, values in ``position`` |
| ``/drillarm/<axis>/reference`` | ``sensor_msgs/msg/JointState`` | ``name=[joint]``, ``position=[r]``, ``velocity=[r_dot]`` |
| ``/drillarm/<axis>/estimate`` | ``sensor_msgs/msg/JointState`` | named vector: ``name=["z1","z2","z3","z4"]``, values in ``position`` |
| ``/drillarm/trajectory`` | ``trajectory_msgs/msg/JointTrajectory`` | ``joint_names`` ⊂ {``slew``, ``pitch``}; points: ``positions`` (rad, m), optional ``velocities``, ``accelerations``, ``time_from_start``; ``header.stamp`` = start (zero: now; SPEC 4.6) |
| ``/drillarm/<axis>/trajectory_status`` | ``diagnostic_msgs/msg/DiagnosticArray`` | one status ``controller_node/<axis>/trajectory``: level OK (in position) / WARN (moving, waiting) / ERROR (last trajectory refused); values ``TRAJECTORY_STATUS_FIELDS`` |
| ``/diagnostics`` | ``diagnostic_msgs/msg/DiagnosticArray`` | one status per node and axis, values as key/value strings |
| ``/clock`` | ``rosgraph_msgs/msg/Clock`` | simulated time (lockstep) |

"Named vector": a JointState whose ``name`` lists the fields and whose ``position`` holds
their values in the same order; readers look fields up by name, never by index.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

GROUND_TRUTH_FIELDS: tuple[str, ...] = (
    "position",         # true position, rad (slew gear angle) or m (cylinder stroke)
    "velocity",         # true velocity, rad/s or m/s
    "applied_current",  # current at the valve after clamp and watchdog, A
    "external_load",    # true external load: T_w in N m (slew) or F_dist in N (pitch)
    "p1",               # true chamber pressure 1, Pa
    "p2",               # true chamber pressure 2, Pa
)
ESTIMATE_FIELDS: tuple[str, ...] = ("z1", "z2", "z3", "z4")
PRESSURE_FIELDS: tuple[str, ...] = ("p1", "p2")
TRAJECTORY_STATUS_FIELDS: tuple[str, ...] = (
    "activity",        # waiting (no sample yet), holding, moving, stopping (motion disabled mid-move)
    "time_left_s",     # until the last point of the active trajectory, s
    "in_position",     # true: at rest within <axis>.motion.position_tolerance of the target
    "target",          # the last point (rad or m)
    "error",           # measured position - target (rad or m)
    "motion_enabled",  # ~/enable / motion_enabled
    "accepted",        # trajectories accepted so far
    "refused",         # trajectories refused so far
    "last_refusal",    # the reason of the last refusal ('' = none)
)

MESSAGE_TYPES = {
    "sensor": JointState,
    "pressure": JointState,
    "valve_current": JointState,
    "ground_truth": JointState,
    "reference": JointState,
    "estimate": JointState,
    "diagnostics": DiagnosticArray,
    "clock": Clock,
    "trajectory": JointTrajectory,
    "trajectory_status": DiagnosticArray,
}
"""Topic kind -> message class."""

PERIODIC_KINDS = frozenset({"sensor", "pressure", "valve_current", "ground_truth", "reference", "estimate", "clock"})
"""Topic kinds with one message per control period (the recorder counts their gaps; analysis aligns
them on the sample grid). /diagnostics, the trajectory input and the trajectory status are events."""

TYPE_NAMES = {
    "sensor": "sensor_msgs/msg/JointState",
    "pressure": "sensor_msgs/msg/JointState",
    "valve_current": "sensor_msgs/msg/JointState",
    "ground_truth": "sensor_msgs/msg/JointState",
    "reference": "sensor_msgs/msg/JointState",
    "estimate": "sensor_msgs/msg/JointState",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "clock": "rosgraph_msgs/msg/Clock",
    "trajectory": "trajectory_msgs/msg/JointTrajectory",
    "trajectory_status": "diagnostic_msgs/msg/DiagnosticArray",
}
"""Topic kind -> ROS type name (as written in bags)."""


def kind_of(topic: str) -> str:
    """Topic kind ('sensor', 'clock', ...) of a drillarm topic name."""
    if topic == "/clock":
        return "clock"
    if topic == "/diagnostics":
        return "diagnostics"
    if topic == "/drillarm/trajectory":
        return "trajectory"
    parts = topic.strip("/").split("/")
    if len(parts) == 3 and parts[0] == "drillarm" and parts[2] in MESSAGE_TYPES:
        return parts[2]
    raise ValueError(f"not a drillarm topic: {topic!r}")


def axis_of(topic: str) -> str | None:
    """Axis of a per-axis topic, None for /clock and /diagnostics."""
    parts = topic.strip("/").split("/")
    return parts[1] if len(parts) == 3 and parts[0] == "drillarm" else None
