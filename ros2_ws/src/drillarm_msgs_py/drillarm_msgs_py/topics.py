"""Topic names of the drillarm graph (SPEC section 8). Pure Python, no rclpy.

The names are a fixed contract: dashboards, bags and users' scripts rely on them.
"""
from __future__ import annotations

AXES: tuple[str, ...] = ("slew", "pitch")
"""The two controlled axes: ``slew`` (gear angle, rad) and ``pitch`` (cylinder stroke, m)."""

JOINT_NAMES: dict[str, str] = {"slew": "slew_gear", "pitch": "pitch_cylinder"}
"""JointState joint name per axis (sensor, reference)."""

POSITION_UNITS: dict[str, str] = {"slew": "rad", "pitch": "m"}
LOAD_UNITS: dict[str, str] = {"slew": "N m", "pitch": "N"}

CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
TRAJECTORY = "/drillarm/trajectory"
"""Reference trajectories and goals for the controller (trajectory_msgs/JointTrajectory, joint names =
the axis names ``slew`` / ``pitch``; SPEC 4.6). Any node on the domain may publish here: secure the
domain on a machine (README, SROS2)."""
ENABLE_SERVICE = "~/enable"
"""controller_node's motion enable (std_srvs/SetBool), relative to the node: ``/controller_node/enable``."""


def _check(axis: str) -> str:
    if axis not in AXES:
        raise ValueError(f"unknown axis {axis!r}; expected one of {AXES}")
    return axis


def sensor(axis: str) -> str:
    """Measured position as the sensor sees it (plant -> controller)."""
    return f"/drillarm/{_check(axis)}/sensor"


def pressure(axis: str) -> str:
    """Chamber pressures p1, p2 in Pa (plant -> controller)."""
    return f"/drillarm/{_check(axis)}/pressure"


def valve_current(axis: str) -> str:
    """Commanded valve current in A (controller -> plant)."""
    return f"/drillarm/{_check(axis)}/valve_current"


def ground_truth(axis: str) -> str:
    """True state, applied current and true load (plant -> scoring only)."""
    return f"/drillarm/{_check(axis)}/ground_truth"


def reference(axis: str) -> str:
    """Reference position and velocity the controller tracks now (controller)."""
    return f"/drillarm/{_check(axis)}/reference"


def estimate(axis: str) -> str:
    """ESO state z1..z4 (controller)."""
    return f"/drillarm/{_check(axis)}/estimate"


def trajectory_status(axis: str) -> str:
    """Progress of the axis's trajectory: activity, time left, in position, last refusal (controller,
    latched)."""
    return f"/drillarm/{_check(axis)}/trajectory_status"


def all_topics(axes: tuple[str, ...] | list[str] = AXES) -> list[str]:
    """Every drillarm topic for the given axes, plus /clock, /diagnostics and the trajectory input (what the
    recorder takes)."""
    out = [CLOCK, DIAGNOSTICS, TRAJECTORY]
    for a in axes:
        out += [sensor(a), pressure(a), valve_current(a), ground_truth(a), reference(a), estimate(a),
                trajectory_status(a)]
    return out
