"""The one offline closed loop: plant + controllers + the reference as the node gets it (SPEC 4.6, 8).

At step k, t_k = k period_ns (integer ns): ``m = plant.measure()[axis]``; the reference set
starts the axis (first step: hold ``m.position``) and applies the trajectories waiting
(``ReferenceSet.begin_step``); ``ref = refs[axis].window(k)``;
``u = ctrl.step(m.position, m.p1, m.p2, ref)``; then ``plant.step(currents)``.

The reference comes from the scenario the way the plant's scenario player sends it to
controller_node before the run (``AxisScenario.trajectory_points``, one trajectory per axis,
stamp 0 = start now) and is sampled by the same :mod:`drillarm_control.axis_reference` code as the
node, so the ROS graph in lockstep reproduces this loop bit for bit. The simulator (:mod:`.simulate`), the
tuner's objective (:mod:`.objective`) and the benchmarks all run this loop; they differ only in
what their ``record`` hook keeps and when it stops the run.
"""
from __future__ import annotations

import math
from collections.abc import Callable

from drillarm_control.axis_reference import AxisReference, ReferenceSet, TrajectoryOptions
from drillarm_control.motion import axis_limits, default_motion
from drillarm_control.trajectory import AxisTrajectory, TrajectoryPoint

OFFLINE_OPTIONS = TrajectoryOptions(allow_steps=True, max_age_s=math.inf)
"""A simulation may step its reference (the step tests); controller_node needs trajectory.allow_steps."""

RecordHook = Callable[[int, dict, dict, dict], bool | None]
"""record(k, meas, refs, currents) after the controllers stepped, before the plant: True stops the run.
``refs`` (axis -> preview window) and ``currents`` are the same dicts every period: copy what you keep."""


def scenario_trajectory(axis: str, axis_scenario) -> AxisTrajectory:
    """What the plant's scenario player sends for ``axis`` before the run (stamp 0 = start now)."""
    return AxisTrajectory(axis, None, tuple(TrajectoryPoint(t, p, v, a) for t, p, v, a in
                                            axis_scenario.trajectory_points()))


class ClosedLoop:
    """See the module docstring. ``controllers``: axis -> controller (reset here from the first
    measurement); the plant simulates every axis of its scenario, the others at 0 A."""

    def __init__(self, plant, controllers: dict, options: TrajectoryOptions = OFFLINE_OPTIONS):
        self.plant = plant
        self.ctrls = controllers
        self.axes = tuple(a for a in plant.axes if a in controllers)
        refs = {}
        for a in self.axes:
            motion = default_motion(a, plant.nominal_params)
            refs[a] = AxisReference(a, axis_limits(a, motion, plant.nominal_params), motion, plant.period_ns,
                                    controllers[a].preview, options)
        self.refs = ReferenceSet(refs)
        for a in self.axes:
            why = self.refs.submit({a: scenario_trajectory(a, plant.scenario.axes[a])})
            if why:
                raise ValueError(f"scenario {plant.scenario.name}: {why}")
        meas = plant.measure()
        for a, c in controllers.items():
            c.reset(meas[a].position, meas[a].p1, meas[a].p2)
        self.currents = dict.fromkeys(plant.axes, 0.0)
        self.k = 0

    def run(self, n: int, record: RecordHook | None = None,
            after: Callable[[int], None] | None = None) -> int:
        """Run steps ``k .. k + n - 1``; returns the steps done (fewer when ``record`` stopped the run)."""
        plant, refs, currents = self.plant, self.refs, self.currents
        period_ns = plant.period_ns
        begin_step, take_refusals, measure = refs.begin_step, refs.take_refusals, plant.measure
        # per axis, what a period calls (bound once: the loop runs ~10^5 periods per PSO evaluation)
        calls = tuple((a, refs[a].window, self.ctrls[a].step) for a in self.axes)
        windows = {}
        done = 0
        for _ in range(n):
            k = self.k
            t_ns = k * period_ns
            meas = measure()
            for a, window, step in calls:
                m = meas[a]
                begin_step(a, t_ns, m.position)
                ref = windows[a] = window(k)
                currents[a] = step(m.position, m.p1, m.p2, ref)
            stop = record is not None and record(k, meas, windows, currents)
            refused = take_refusals()
            if refused:   # the scenario's reference is not one the controller node would accept
                raise ValueError(f"scenario {plant.scenario.name}: {refused[0][1]}")
            if stop:
                return done
            plant.step(currents)
            if after is not None:
                after(k)
            self.k += 1
            done += 1
        return done
