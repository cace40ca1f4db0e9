"""Conversions between drillarm messages and plain Python values (SPEC section 8).

Times are float seconds in the messages' ``header.stamp``. Every function here is the one
place its mapping is written; nodes, recorder and analysis all call these.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .topics import JOINT_NAMES
from .types import ESTIMATE_FIELDS, GROUND_TRUTH_FIELDS, PRESSURE_FIELDS

NS_PER_S = 1_000_000_000


def time_to_ns(t_s: float) -> int:
    """Seconds -> integer nanoseconds, rounded (lockstep periods stay exact)."""
    return int(round(t_s * NS_PER_S))


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def stamp_to_ns(stamp: Time) -> int:
    return stamp.sec * NS_PER_S + stamp.nanosec


def stamp_to_s(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def clock_msg(ns: int) -> Clock:
    return Clock(clock=ns_to_stamp(ns))


def _joint_state(ns: int, names: Sequence[str], position: Sequence[float] = (),
                 velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(ns)
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


# --- sensor: measured position --------------------------------------------------------
def sensor_msg(axis: str, ns: int, position: float) -> JointState:
    """Measured position in rad (slew) or m (pitch)."""
    return _joint_state(ns, [JOINT_NAMES[axis]], position=[position])


def sensor_value(msg: JointState) -> float:
    return msg.position[0] if len(msg.position) else math.nan


# --- pressure: p1, p2 in Pa ------------------------------------------------------------
def pressure_msg(ns: int, p1: float, p2: float) -> JointState:
    return _joint_state(ns, PRESSURE_FIELDS, position=[p1, p2])


def pressure_values(msg: JointState) -> tuple[float, float]:
    if len(msg.position) < 2:
        return (math.nan, math.nan)
    return (msg.position[0], msg.position[1])


# --- valve current command in A ---------------------------------------------------------
def valve_current_msg(axis: str, ns: int, current_a: float) -> JointState:
    """``ns`` is the stamp of the sensor sample this command answers (lockstep key)."""
    return _joint_state(ns, [JOINT_NAMES[axis]], effort=[current_a])


def valve_current_value(msg: JointState) -> float:
    return msg.effort[0] if len(msg.effort) else math.nan


# --- named vectors (ground truth, estimate) ---------------------------------------------
def named_vector_msg(ns: int, fields: Sequence[str], values: Sequence[float]) -> JointState:
    if len(fields) != len(values):
        raise ValueError(f"{len(fields)} fields but {len(values)} values")
    return _joint_state(ns, fields, position=values)


def named_vector_values(msg: JointState) -> dict[str, float]:
    return dict(zip(msg.name, msg.position, strict=False))


def ground_truth_msg(ns: int, values: Mapping[str, float]) -> JointState:
    """``values`` keys: GROUND_TRUTH_FIELDS (SI units, see types.py)."""
    return named_vector_msg(ns, GROUND_TRUTH_FIELDS, [values[k] for k in GROUND_TRUTH_FIELDS])


def estimate_msg(ns: int, z: Sequence[float]) -> JointState:
    """ESO state z1..z4: position, velocity, acceleration, lumped disturbance (SPEC 4.1)."""
    return named_vector_msg(ns, ESTIMATE_FIELDS, z)


# --- reference --------------------------------------------------------------------------
def reference_msg(axis: str, ns: int, position: float, velocity: float) -> JointState:
    return _joint_state(ns, [JOINT_NAMES[axis]], position=[position], velocity=[velocity])


def reference_values(msg: JointState) -> tuple[float, float]:
    pos = msg.position[0] if len(msg.position) else math.nan
    vel = msg.velocity[0] if len(msg.velocity) else math.nan
    return pos, vel


# --- trajectories -----------------------------------------------------------------------
TrajectoryPointValues = tuple[int, tuple[float, ...], tuple[float, ...] | None, tuple[float, ...] | None]
"""(time_from_start ns, positions, velocities or None, accelerations or None), one value per joint."""


def trajectory_msg(stamp_ns: int, joints: Sequence[str],
                   points: Sequence[TrajectoryPointValues]) -> JointTrajectory:
    """A JointTrajectory; ``stamp_ns`` 0 = start now (SPEC 4.6)."""
    msg = JointTrajectory()
    msg.header.stamp = ns_to_stamp(int(stamp_ns))
    msg.joint_names = list(joints)
    for t_ns, pos, vel, acc in points:
        p = JointTrajectoryPoint()
        p.positions = [float(v) for v in pos]
        p.velocities = [float(v) for v in vel] if vel is not None else []
        p.accelerations = [float(v) for v in acc] if acc is not None else []
        sec, nsec = divmod(int(t_ns), NS_PER_S)
        p.time_from_start = Duration(sec=sec, nanosec=nsec)
        msg.points.append(p)
    return msg


def trajectory_values(msg: JointTrajectory) -> tuple[int, tuple[str, ...], list[TrajectoryPointValues]]:
    """(stamp ns, joint names, points) of a JointTrajectory; ValueError says what is malformed
    (a point whose positions, velocities or accelerations do not give one value per joint)."""
    joints = tuple(msg.joint_names)
    n = len(joints)
    out: list[TrajectoryPointValues] = []
    for i, p in enumerate(msg.points):
        if len(p.positions) != n:
            raise ValueError(f"point {i} has {len(p.positions)} positions for {n} joint(s)")
        for name, arr in (("velocities", p.velocities), ("accelerations", p.accelerations)):
            if len(arr) not in (0, n):
                raise ValueError(f"point {i} has {len(arr)} {name} for {n} joint(s) "
                                 "(give none or one per joint)")
        t_ns = p.time_from_start.sec * NS_PER_S + p.time_from_start.nanosec
        out.append((t_ns, tuple(float(v) for v in p.positions),
                    tuple(float(v) for v in p.velocities) if len(p.velocities) else None,
                    tuple(float(v) for v in p.accelerations) if len(p.accelerations) else None))
    return stamp_to_ns(msg.header.stamp), joints, out


# --- diagnostics ------------------------------------------------------------------------
LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN,
          "ERROR": DiagnosticStatus.ERROR, "STALE": DiagnosticStatus.STALE}


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


def diagnostic_status(name: str, hardware_id: str, level: str, message: str,
                      values: Mapping[str, object]) -> DiagnosticStatus:
    """``level``: one of OK, WARN, ERROR, STALE. Values are written as strings (floats with repr)."""
    st = DiagnosticStatus()
    st.level = LEVELS[level]
    st.name = name
    st.hardware_id = hardware_id
    st.message = message
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return st


def diagnostic_array(ns: int, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = ns_to_stamp(ns)
    arr.status = list(statuses)
    return arr


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def is_finite(*values: float) -> bool:
    """True when every value is a finite float (NaN and inf never reach the valve)."""
    return all(math.isfinite(v) for v in values)
