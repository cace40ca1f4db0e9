"""The scenario player: a scenario's reference moves as the trajectories controller_node receives (SPEC 4.6).

plant_node plays them (parameter ``play_reference``) to each new subscriber of
``/drillarm/trajectory``; tests that stand in for the plant send the same messages. One
JointTrajectory per axis (joint name = the axis), from plant time ``t_ns`` on
(:meth:`drillarm_plant.scenarios.AxisScenario.trajectory_from`).
"""
from __future__ import annotations

from drillarm_msgs_py import conversions as cv

from .scenarios import Scenario, load_scenario


def trajectory_messages(scenario: str | Scenario, t_ns: int = 0, origin_ns: int = 0) -> list:
    """The JointTrajectory messages of ``scenario`` from plant time ``t_ns`` (ns from the stamp origin
    ``origin_ns``): stamp 0 (start now) at the start of the run, else ``origin_ns + start``."""
    sc = load_scenario(scenario)
    out = []
    for axis, ax in sc.axes.items():
        start, pts = ax.trajectory_from(t_ns)
        stamp = 0 if start == 0 else origin_ns + start
        out.append(cv.trajectory_msg(stamp, [axis], [(t, (p,), (v,), (a,)) for t, p, v, a in pts]))
    return out
