"""The reference of one controlled axis: trajectories in, the preview out, progress reported (SPEC 4.6).

:class:`AxisReference` is what controller_node, the offline closed loop and the tests share:

- :class:`ReferenceSet` ``submit`` queues a trajectory message after the checks that need no
  state (immediate refusal); ``begin_step(axis, t_ns, y)`` at the start of each control step
  splices the queued messages in at that sample's time (so a trajectory takes effect at the first
  control step after it arrived, the same step in lockstep and offline), all joints of a message
  or none, leaving the reference as it was on a refusal;
- ``window(k)`` / ``preview(t_ns)`` is the reference preview the controller tracks;
- ``status(t_ns)`` says whether a trajectory is active, the time left, whether the axis is
  in position, and the last refusal.

Before the first step the axis has no reference; the first step holds the measured position
until a trajectory arrives (start-up on a machine). With motion disabled, trajectories are
refused and a move in progress is stopped within the limits (:func:`trajectory.stop`).
Pure Python; no rclpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from drillarm_msgs_py.schema import setting

from .motion import MotionSettings
from .trajectory import (
    NS_PER_S,
    AxisLimits,
    AxisTrajectory,
    GridSampler,
    Timeline,
    TrajectoryRefused,
    check_points,
    splice,
    stop,
)

__all__ = ["Activity", "AxisReference", "ReferenceSet", "ReferenceStatus", "TrajectoryOptions"]


class Activity(Enum):
    """What the axis's reference does (the status topic's ``activity``)."""

    WAITING = "waiting"      # no sample yet: no reference
    HOLDING = "holding"      # at rest on the last point (or the start-up position)
    MOVING = "moving"        # a trajectory or goal is being followed
    STOPPING = "stopping"    # motion was disabled during a move: coming to rest


@dataclass(frozen=True)
class ReferenceStatus:
    """Progress of one axis (status topic and /diagnostics)."""

    activity: Activity
    time_left_s: float
    in_position: bool
    target: float
    error: float
    motion_enabled: bool
    accepted: int
    refused: int
    last_refusal: str


@dataclass(frozen=True)
class TrajectoryOptions:
    """How trajectories are judged: the parameters ``trajectory.<field>`` (the same for every axis)."""

    allow_steps: bool = setting(False, "accept reference steps: a first point at time_from_start 0 away from "
                                "the reference, or two points at one time (simulation step tests; a machine "
                                "keeps false)")
    max_age_s: float = setting(0.5, "refuse a trajectory whose header.stamp lies further in the past "
                               "(a sender "
                               "with a wrong clock); a zero stamp means now", unit="s", range=(0.0, 1e9))


class AxisReference:
    """The reference of one axis (see the module docstring); :class:`ReferenceSet` feeds it."""

    def __init__(self, axis: str, limits: AxisLimits, motion: MotionSettings, period_ns: int, preview: int,
                 options: TrajectoryOptions | None = None):
        self.axis = axis
        self.limits = limits
        self.motion = motion
        self.options = options or TrajectoryOptions()
        self.period_ns = int(period_ns)
        self.n_preview = int(preview)
        self.timeline: Timeline | None = None
        self.sampler: GridSampler | None = None
        self.enabled = True
        self.stopping = False
        self.accepted = 0
        self.refused = 0
        self.last_refusal = ""
        self._in_since_ns: int | None = None
        self._in_position = False
        self._error = math.nan

    @property
    def started(self) -> bool:
        return self.timeline is not None

    def start(self, y: float) -> None:
        """First step: hold the measured position ``y`` until a trajectory comes."""
        self.timeline = Timeline(y)
        self.sampler = GridSampler(self.timeline, self.period_ns, self.n_preview)

    def retime(self, period_ns: int, preview: int) -> None:
        """A new control period or preview length (controllers rebuilt): same reference, new grid."""
        self.period_ns, self.n_preview = int(period_ns), int(preview)
        if self.timeline is not None:
            self.sampler = GridSampler(self.timeline, self.period_ns, self.n_preview)

    def check(self, traj: AxisTrajectory) -> None:
        """The checks that need no reference state (TrajectoryRefused)."""
        if not self.enabled:
            raise TrajectoryRefused(f"{self.axis}: motion is disabled (call ~/enable with true, or set "
                                    "motion_enabled)")
        check_points(traj, self.limits, allow_steps=self.options.allow_steps)

    def plan(self, traj: AxisTrajectory, t_ns: int) -> Timeline:
        """The reference with ``traj`` spliced in at ``t_ns`` (a copy; TrajectoryRefused)."""
        self.check(traj)
        cand = self.timeline.copy()
        splice(cand, traj, t_ns, self.limits, allow_steps=self.options.allow_steps,
               jump_tolerance=self.motion.position_tolerance, max_age_s=self.options.max_age_s)
        return cand

    def commit(self, cand: Timeline) -> None:
        self.timeline.assign(cand)
        self.accepted += 1
        self.stopping = False
        self._in_since_ns = None
        self._in_position = False

    def refuse(self, why: str) -> None:
        self.refused += 1
        self.last_refusal = why

    def set_enabled(self, enabled: bool, t_ns: int | None) -> None:
        """Motion enable; disabling during a move stops it within the limits from ``t_ns``."""
        if enabled == self.enabled:
            return
        self.enabled = enabled
        if enabled:
            self.stopping = False
            return
        if self.timeline is not None and t_ns is not None and self.timeline.end_s > t_ns / NS_PER_S:
            stop(self.timeline, t_ns, self.limits)
            self.stopping = True

    def set_limits(self, limits: AxisLimits, motion: MotionSettings) -> None:
        self.limits, self.motion = limits, motion

    # --- per step -------------------------------------------------------------------------------
    def window(self, k: int) -> np.ndarray:
        """The preview at sample k on the grid (a view)."""
        return self.sampler.window(k)

    def preview(self, t_ns: int) -> tuple[np.ndarray, float]:
        """Preview positions and the reference velocity at ``t_ns`` (on or off the grid)."""
        if t_ns >= 0 and t_ns % self.period_ns == 0:
            k = t_ns // self.period_ns
            return self.sampler.window(k), self.sampler.velocity(k)
        return self.sampler.at_ns(t_ns)

    def judge(self, t_ns: int, y: float) -> None:
        """In position: the reference has ended and |y - target| <= tolerance for settle_time_s."""
        tl = self.timeline
        self._error = y - tl.final if math.isfinite(y) else math.nan
        ended = tl.end_s <= t_ns / NS_PER_S
        if ended and abs(self._error) <= self.motion.position_tolerance:
            if self._in_since_ns is None:
                self._in_since_ns = t_ns
            self._in_position = (t_ns - self._in_since_ns) / NS_PER_S >= self.motion.settle_time_s
        else:
            self._in_since_ns = None
            self._in_position = False

    def status(self, t_ns: int) -> ReferenceStatus:
        tl = self.timeline
        if tl is None:
            return ReferenceStatus(Activity.WAITING, 0.0, False, math.nan, math.nan, self.enabled,
                                   self.accepted,
                                   self.refused, self.last_refusal)
        left = max(0.0, tl.end_s - t_ns / NS_PER_S) if math.isfinite(tl.end_s) else 0.0
        act = Activity.HOLDING if left <= 0.0 else (Activity.STOPPING if self.stopping else Activity.MOVING)
        return ReferenceStatus(act, left, self._in_position, tl.final, self._error, self.enabled,
                               self.accepted,
                               self.refused, self.last_refusal)


class ReferenceSet:
    """The references of the controlled axes and the trajectories waiting to be applied.

    ``submit`` takes one JointTrajectory's part per joint (all or nothing: a refusal of one joint
    refuses the message); ``begin_step(axis, t_ns, y)`` at each control step starts the axis and
    applies, at ``t_ns``, every waiting message whose axes have all started. Refusals are returned
    by ``take_refusals`` for the node to log and report.
    """

    def __init__(self, refs: dict[str, AxisReference]):
        self.refs = refs
        self.pending: list[dict[str, AxisTrajectory]] = []
        self._refusals: list[tuple[tuple[str, ...], str]] = []

    def __getitem__(self, axis: str) -> AxisReference:
        return self.refs[axis]

    def refuse(self, axes: tuple[str, ...], why: str) -> str:
        for a in axes:
            if a in self.refs:
                self.refs[a].refuse(why)
        self._refusals.append((axes, why))
        return why

    def submit(self, trajs: dict[str, AxisTrajectory]) -> str:
        """Queue a message's trajectories; '' or the reason the message is refused at once."""
        unknown = sorted(set(trajs) - set(self.refs))
        if unknown:
            return self.refuse(tuple(self.refs), f"unknown joint {unknown[0]!r} (this controller: "
                                                 f"{', '.join(self.refs)})")
        try:
            for a, tr in trajs.items():
                self.refs[a].check(tr)
        except TrajectoryRefused as exc:
            return self.refuse(tuple(trajs), str(exc))
        self.pending.append(trajs)
        return ""

    def begin_step(self, axis: str, t_ns: int, y: float) -> None:
        ref = self.refs[axis]
        if not ref.started:
            ref.start(y)
        if self.pending:
            waiting = []
            for msg in self.pending:
                if all(self.refs[a].started for a in msg):
                    self._apply(msg, t_ns)
                else:
                    waiting.append(msg)
            self.pending = waiting
        ref.judge(t_ns, y)

    def _apply(self, msg: dict[str, AxisTrajectory], t_ns: int) -> None:
        try:
            planned = {a: self.refs[a].plan(tr, t_ns) for a, tr in msg.items()}
        except TrajectoryRefused as exc:
            self.refuse(tuple(msg), str(exc))
            return
        for a, cand in planned.items():
            self.refs[a].commit(cand)

    def set_enabled(self, enabled: bool, t_ns: int | None) -> None:
        if not enabled:
            self.pending.clear()
        for ref in self.refs.values():
            ref.set_enabled(enabled, t_ns)

    def take_refusals(self) -> list[tuple[tuple[str, ...], str]]:
        if not self._refusals:      # the common case, every control period: no new list
            return []
        out, self._refusals = self._refusals, []
        return out
