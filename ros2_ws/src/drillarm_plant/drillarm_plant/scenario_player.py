"""The scenario player: a scenario's reference moves as the trajectories controller_node receives (SPEC 4.6).

plant_node plays them (parameter ``play_reference``) to each new subscriber of
``/drillarm/trajectory``; tests that stand in for the plant send the same messages. One
JointTrajectory per axis (joint name = the axis) with the points of
:meth:`drillarm_plant.scenarios.AxisScenario.trajectory_points`:

- at the start of the run: stamp 0 (start now: the controller's first control step, t = 0);
- later, to a subscriber that joined a running scenario: the same points at the same plant
  times, stamped with a non-zero time (lockstep: plant time 1 ns, the points from then on, counted
  from it, since stamp 0 would mean "now"; realtime: the stamp origin). A controller that follows
  the scenario already gets the reference it has, to the last bit; one that joined takes the rest.
"""
from __future__ import annotations

from drillarm_msgs_py import conversions as cv

from .scenarios import Scenario, load_scenario

LOCKSTEP_RESEND_NS = 1
"""Lockstep: the stamp of a re-sent scenario, plant time in ns (the smallest that is not 'now')."""


def trajectory_messages(scenario: str | Scenario, stamp_ns: int = 0, from_ns: int = 0) -> list:
    """The JointTrajectory messages of ``scenario``: header.stamp ``stamp_ns`` (0 = start now), the points
    at plant times >= ``from_ns`` (ns from the stamp origin), their time_from_start counted from it."""
    sc = load_scenario(scenario)
    out = []
    for axis, ax in sc.axes.items():
        pts = [(t - from_ns, (p,), (v,), (a,)) for t, p, v, a in ax.trajectory_points() if t >= from_ns]
        out.append(cv.trajectory_msg(stamp_ns, [axis], pts))
    return out


def resend_messages(scenario: str | Scenario, clock_mode: str, origin_ns: int) -> list:
    """What a subscriber that joined a running scenario gets (see the module docstring)."""
    if clock_mode == "lockstep":
        return trajectory_messages(scenario, LOCKSTEP_RESEND_NS, LOCKSTEP_RESEND_NS)
    return trajectory_messages(scenario, origin_ns, 0)
