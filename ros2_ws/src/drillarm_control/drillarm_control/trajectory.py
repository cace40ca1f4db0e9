"""Reference trajectories of one axis: validation, splicing, goals and sampling (SPEC 4.6).

The controller's reference is a :class:`Timeline` per axis: contiguous :class:`Segment` s on
the axis's time axis (s, relative to the run's stamp origin), then a hold of the last
position. A trajectory (``trajectory_msgs/JointTrajectory`` semantics, as in ros2_controllers'
joint_trajectory_controller) is spliced in at its start time ``ts``; goals (one point at
``time_from_start`` 0) and stops are planned moves within :class:`AxisLimits`.

Interpolation between points (SPEC 4.6): quintic where both points give velocity and
acceleration, cubic where both give velocity, linear otherwise. A quintic whose end
velocities and accelerations are all 0 is evaluated as ``p0 + d s^3 (10 - 15 s + 6 s^2)``,
``s = (t - t0)/(t1 - t0)``, exactly the scenario moves of SPEC 5, so a scenario replayed as a
trajectory gives the same reference to the last bit. Two points with the same time are a
step (only with ``allow_steps``).

Pure Python + numpy; no rclpy. The node, the offline closed loop and the tests share it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

NS_PER_S = 1_000_000_000


class Interp(Enum):
    """Interpolation of a segment (SPEC 4.6)."""

    HOLD = "hold"
    LINEAR = "linear"
    CUBIC = "cubic"
    QUINTIC = "quintic"


class TrajectoryRefused(ValueError):
    """A trajectory that is not applied; ``str()`` is the reason shown to the caller."""


@dataclass(frozen=True)
class AxisLimits:
    """What the axis can do: position range (rad or m), speed (per s) and acceleration (per s^2)."""

    y_min: float
    y_max: float
    v_max: float
    a_max: float


@dataclass(frozen=True)
class TrajectoryPoint:
    """One point: ``t_ns`` after the trajectory's start (time_from_start), position, and
    optionally velocity and acceleration (None = not given)."""

    t_ns: int
    position: float
    velocity: float | None = None
    acceleration: float | None = None


@dataclass(frozen=True)
class AxisTrajectory:
    """The part of a JointTrajectory for one joint. ``start_ns``: start on the axis's time axis,
    ns from the stamp origin; None = start now (header.stamp zero)."""

    joint: str
    start_ns: int | None
    points: tuple[TrajectoryPoint, ...]

    @property
    def is_goal(self) -> bool:
        """One point at time_from_start 0: 'go there' (a planned move, :func:`plan_move`)."""
        return len(self.points) == 1 and self.points[0].t_ns == 0


@dataclass(frozen=True)
class State:
    """Reference position, velocity and acceleration at one instant."""

    position: float
    velocity: float = 0.0
    acceleration: float = 0.0


@dataclass(frozen=True)
class Segment:
    """The reference on [t0, t1) s from (p0, v0, a0) to (p1, v1, a1); ``HOLD`` is p0 throughout."""

    t0: float
    t1: float
    kind: Interp
    p0: float
    p1: float
    v0: float = 0.0
    v1: float = 0.0
    a0: float = 0.0
    a1: float = 0.0

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration at times ``t`` s (inside [t0, t1))."""
        if self.kind is Interp.HOLD or self.t1 <= self.t0:
            z = np.zeros(t.shape)
            return np.full(t.shape, self.p0), z, z.copy()
        dur = self.t1 - self.t0
        s = (t - self.t0) / dur
        d = self.p1 - self.p0
        if self.kind is Interp.LINEAR:
            return self.p0 + d * s, np.full(t.shape, d / dur), np.zeros(t.shape)
        if self.kind is Interp.CUBIC:
            v0, v1 = self.v0 * dur, self.v1 * dur          # tangents in units of s
            pos = self.p0 + d * (3.0 - 2.0 * s) * s * s + v0 * s * (1.0 - s) ** 2 + v1 * s * s * (s - 1.0)
            ds = 6.0 * d * s * (1.0 - s) + v0 * (1.0 - s) * (1.0 - 3.0 * s) + v1 * s * (3.0 * s - 2.0)
            dds = 6.0 * d * (1.0 - 2.0 * s) + v0 * (6.0 * s - 4.0) + v1 * (6.0 * s - 2.0)
            return pos, ds / dur, dds / (dur * dur)
        # quintic: the rest-to-rest form of SPEC 5, plus the Hermite terms of non-zero end derivatives
        pos = self.p0 + d * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)
        ds = d * 30.0 * s * s * (1.0 - s) ** 2
        dds = d * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
        if self.v0 or self.v1 or self.a0 or self.a1:
            v0, v1 = self.v0 * dur, self.v1 * dur
            a0, a1 = self.a0 * dur * dur, self.a1 * dur * dur
            s2, s3, s4, s5 = s * s, s ** 3, s ** 4, s ** 5
            pos = pos + (v0 * (s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5) + v1 * (-4.0 * s3 + 7.0 * s4 - 3.0 * s5)
                         + 0.5 * a0 * (s2 - 3.0 * s3 + 3.0 * s4 - s5) + 0.5 * a1 * (s3 - 2.0 * s4 + s5))
            ds = ds + (v0 * (1.0 - 18.0 * s2 + 32.0 * s3 - 15.0 * s4)
                       + v1 * (-12.0 * s2 + 28.0 * s3 - 15.0 * s4)
                       + 0.5 * a0 * (2.0 * s - 9.0 * s2 + 12.0 * s3 - 5.0 * s4)
                       + 0.5 * a1 * (3.0 * s2 - 8.0 * s3 + 5.0 * s4))
            dds = dds + (v0 * (-36.0 * s + 96.0 * s2 - 60.0 * s3) + v1 * (-24.0 * s + 84.0 * s2 - 60.0 * s3)
                         + 0.5 * a0 * (2.0 - 18.0 * s + 36.0 * s2 - 20.0 * s3)
                         + 0.5 * a1 * (6.0 * s - 24.0 * s2 + 20.0 * s3))
        return pos, ds / dur, dds / (dur * dur)


def _interp_of(a: TrajectoryPoint, b: TrajectoryPoint) -> Interp:
    if None not in (a.velocity, b.velocity, a.acceleration, b.acceleration):
        return Interp.QUINTIC
    if None not in (a.velocity, b.velocity):
        return Interp.CUBIC
    return Interp.LINEAR


def _ns_to_s(ns: int) -> float:
    # a division, not ns * 1e-9: round(t * 1e9) / 1e9 gives back t for the decimal times of a scenario
    return ns / NS_PER_S


@dataclass(frozen=True)
class Piece:
    """``segment`` in force on [start, end) s (a segment may be cut at either end; it keeps its shape)."""

    start: float
    end: float
    segment: Segment


class Timeline:
    """The reference of one axis (see the module docstring); times in s from the stamp origin."""

    def __init__(self, initial: float):
        self.pieces: list[Piece] = []
        self.final = float(initial)       # held after the last piece (and before the first)
        self.version = 0                  # changes with every splice (samplers re-evaluate)

    @property
    def end_s(self) -> float:
        """When the last piece ends (the hold of ``final`` starts), s."""
        return self.pieces[-1].end if self.pieces else -math.inf

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration at times ``t`` s (numpy array)."""
        t = np.asarray(t, dtype=float)
        pos = np.full(t.shape, self.final)
        vel = np.zeros(t.shape)
        acc = np.zeros(t.shape)
        for pc in self.pieces:
            sel = (t >= pc.start) & (t < pc.end)
            if not sel.any():
                continue
            p, v, a = pc.segment.evaluate(t[sel])
            pos[sel], vel[sel], acc[sel] = p, v, a
        return pos, vel, acc

    def state(self, t_s: float) -> State:
        """The reference state at ``t_s`` s."""
        p, v, a = self.sample(np.array([t_s]))
        return State(float(p[0]), float(v[0]), float(a[0]))

    def copy(self) -> Timeline:
        tl = Timeline(self.final)
        tl.pieces = list(self.pieces)
        return tl

    def assign(self, other: Timeline) -> None:
        """Take ``other``'s reference (samplers of this timeline see the change)."""
        self.pieces = list(other.pieces)
        self.final = other.final
        self.version += 1

    def replace_from(self, t_s: float, pieces: list[Piece], final: float) -> None:
        """Keep the reference before ``t_s`` and continue with ``pieces`` (which start at ``t_s``)."""
        kept: list[Piece] = []
        for pc in self.pieces:
            if pc.end <= t_s:
                kept.append(pc)
            elif pc.start < t_s:
                kept.append(Piece(pc.start, t_s, pc.segment))   # keeps its shape up to t_s
        last_end = kept[-1].end if kept else -math.inf
        if last_end < t_s:   # the hold of the old final value up to t_s
            kept.append(Piece(last_end, t_s, Segment(last_end, t_s, Interp.HOLD, self.final, self.final)))
        self.pieces = kept + pieces
        self.final = float(final)
        self.version += 1


# --- validation ------------------------------------------------------------------------------
LIMIT_SLACK = 1e-6
"""Relative slack on the speed and acceleration limits (rounding of a trajectory that is exactly at them)."""
CHECK_SAMPLES = 64
"""Samples per segment in the speed and acceleration check."""


def _finite(x: float | None) -> bool:
    return x is None or math.isfinite(x)


def check_points(traj: AxisTrajectory, limits: AxisLimits, *, allow_steps: bool = False) -> None:
    """Refuse (TrajectoryRefused) what no axis of these limits can follow; the checks that need the
    current reference are in :func:`splice`."""
    if not traj.points:
        raise TrajectoryRefused(f"{traj.joint}: the trajectory has no points")
    prev = None
    for i, p in enumerate(traj.points):
        if not (_finite(p.position) and p.position is not None and _finite(p.velocity)
                and _finite(p.acceleration)):
            raise TrajectoryRefused(f"{traj.joint}: point {i} has a non-finite value "
                                    f"(position {p.position!r}, velocity {p.velocity!r}, "
                                    f"acceleration {p.acceleration!r})")
        if p.t_ns < 0:
            raise TrajectoryRefused(f"{traj.joint}: point {i} has a negative time_from_start")
        if not limits.y_min <= p.position <= limits.y_max:
            raise TrajectoryRefused(f"{traj.joint}: point {i} position {p.position:g} is outside the axis "
                                    f"limits [{limits.y_min:g}, {limits.y_max:g}]")
        if p.velocity is not None and abs(p.velocity) > limits.v_max * (1 + LIMIT_SLACK):
            raise TrajectoryRefused(f"{traj.joint}: point {i} velocity {p.velocity:g} exceeds the axis's "
                                    f"{limits.v_max:g}")
        if p.acceleration is not None and abs(p.acceleration) > limits.a_max * (1 + LIMIT_SLACK):
            raise TrajectoryRefused(f"{traj.joint}: point {i} acceleration {p.acceleration:g} exceeds the "
                                    f"axis's {limits.a_max:g}")
        if prev is not None:
            if p.t_ns < prev.t_ns or (p.t_ns == prev.t_ns and not allow_steps):
                raise TrajectoryRefused(f"{traj.joint}: time_from_start does not increase at point {i} "
                                        f"({prev.t_ns * 1e-9:g} s, then {p.t_ns * 1e-9:g} s)")
        prev = p
    last = traj.points[-1]
    if (last.velocity or 0.0) != 0.0 or (last.acceleration or 0.0) != 0.0:
        raise TrajectoryRefused(f"{traj.joint}: the last point must be at rest (velocity and acceleration "
                                "0): "
                                "the arm holds it")


def check_segments(joint: str, segments: list[Segment], limits: AxisLimits) -> None:
    """Refuse segments whose speed or acceleration the axis cannot give, or that leave its range."""
    v_lim = limits.v_max * (1 + LIMIT_SLACK)
    a_lim = limits.a_max * (1 + LIMIT_SLACK)
    for seg in segments:
        if seg.kind is Interp.HOLD or seg.t1 <= seg.t0:
            continue
        t = seg.t0 + (seg.t1 - seg.t0) * np.linspace(0.0, 1.0, CHECK_SAMPLES + 1)
        p, v, a = seg.evaluate(t)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
            raise TrajectoryRefused(f"{joint}: the trajectory is not finite between {seg.t0:g} "
                                    f"and {seg.t1:g} s")
        i = int(np.argmax(np.abs(v)))
        if abs(v[i]) > v_lim:
            raise TrajectoryRefused(f"{joint}: speed {abs(v[i]):.4g} at {t[i]:.3f} s exceeds the axis's "
                                    f"{limits.v_max:.4g} (make the move slower)")
        i = int(np.argmax(np.abs(a)))
        if abs(a[i]) > a_lim:
            raise TrajectoryRefused(f"{joint}: acceleration {abs(a[i]):.4g} at {t[i]:.3f} s exceeds "
                                    "the axis's "
                                    f"{limits.a_max:.4g} (make the move slower)")
        if p.min() < limits.y_min - 1e-12 or p.max() > limits.y_max + 1e-12:
            raise TrajectoryRefused(f"{joint}: the interpolated reference leaves the axis limits "
                                    f"[{limits.y_min:g}, {limits.y_max:g}] between {seg.t0:g} "
                                    f"and {seg.t1:g} s")


# --- planned moves ---------------------------------------------------------------------------
def plan_move(t0: float, start: State, target: float, limits: AxisLimits) -> Segment:
    """A quintic from ``start`` at ``t0`` s to rest at ``target``, as short as the limits allow.

    From rest the duration is the larger of ``1.875 |d| / v_max`` and ``sqrt(5.7735 |d| / a_max)``
    (the peak speed and acceleration of the rest-to-rest quintic, SPEC 4.6); from a moving state
    it is lengthened until the sampled speed and acceleration are within the limits.
    """
    d = abs(target - start.position)
    dur = max(1.875 * d / limits.v_max, math.sqrt(5.7735026918962584 * d / limits.a_max), 1e-3)
    for _ in range(200):
        seg = Segment(t0, t0 + dur, Interp.QUINTIC, start.position, float(target), start.velocity, 0.0,
                      start.acceleration, 0.0)
        t = seg.t0 + dur * np.linspace(0.0, 1.0, CHECK_SAMPLES + 1)
        _, v, a = seg.evaluate(t)
        if np.max(np.abs(v)) <= limits.v_max * (1 + LIMIT_SLACK) and np.max(np.abs(a)) <= limits.a_max * (
                1 + LIMIT_SLACK):
            return seg
        dur *= 1.1
    return seg


def plan_stop(t0: float, start: State, limits: AxisLimits) -> Segment:
    """Come to rest from ``start`` within the limits: a quintic to ``p + v T / 2`` (the distance of
    a linear speed ramp over T), T the shortest such that speed and acceleration stay within the
    limits, the target clipped to the axis range."""
    v = start.velocity
    dur = max(1.5 * abs(v) / limits.a_max, 1e-3)
    for _ in range(200):
        target = min(max(start.position + 0.5 * v * dur, limits.y_min), limits.y_max)
        seg = Segment(t0, t0 + dur, Interp.QUINTIC, start.position, target, v, 0.0, start.acceleration, 0.0)
        t = seg.t0 + dur * np.linspace(0.0, 1.0, CHECK_SAMPLES + 1)
        _, vv, aa = seg.evaluate(t)
        if np.max(np.abs(vv)) <= limits.v_max * (1 + LIMIT_SLACK) + abs(v) and np.max(np.abs(aa)) <= (
                limits.a_max * (1 + LIMIT_SLACK)):
            return seg
        dur *= 1.1
    return seg


# --- splicing --------------------------------------------------------------------------------
def _pieces_from(traj: AxisTrajectory, start_ns: int, here: State) -> list[Piece]:
    """The trajectory's pieces as if it were spliced at ``start_ns`` from the reference state ``here``:
    to the first point with that point's interpolation (unless it is at the start), then point to
    point; two points at one time are a step."""
    start_s = _ns_to_s(start_ns)
    pieces: list[Piece] = []
    first = traj.points[0]
    if first.t_ns == 0:
        prev_t, prev, rest = start_s, first, traj.points[1:]
    else:
        prev_t, rest = start_s, traj.points
        prev = TrajectoryPoint(0, here.position,
                               here.velocity if first.velocity is not None else None,
                               here.acceleration if first.acceleration is not None else None)
    for p in rest:
        t = _ns_to_s(start_ns + p.t_ns)
        if t == prev_t:   # a step (allow_steps): the reference switches at t
            prev = p
            continue
        seg = Segment(prev_t, t, _interp_of(prev, p), prev.position, p.position, prev.velocity or 0.0,
                      p.velocity or 0.0, prev.acceleration or 0.0, p.acceleration or 0.0)
        pieces.append(Piece(prev_t, t, seg))
        prev_t, prev = t, p
    if not pieces:
        pieces.append(Piece(prev_t, prev_t, Segment(prev_t, prev_t, Interp.HOLD, prev.position,
                                                    prev.position)))
    return pieces


def _value_at(pieces: list[Piece], t_s: float, final: float) -> float:
    for pc in pieces:
        if pc.start <= t_s < pc.end:
            return float(pc.segment.evaluate(np.array([t_s]))[0][0])
    return final


def splice(timeline: Timeline, traj: AxisTrajectory, now_ns: int, limits: AxisLimits, *,
           allow_steps: bool = False, jump_tolerance: float = 0.0, max_age_s: float = math.inf) -> float:
    """Validate ``traj`` and splice it into ``timeline`` (SPEC 4.6); returns the splice time, s.

    The trajectory is placed at its start (``now_ns`` for a zero stamp): from the reference state
    there to its first point with that point's interpolation, so a new trajectory never makes the
    reference jump; a first point at time_from_start 0 that is more than ``jump_tolerance`` from the
    reference is a step (refused unless ``allow_steps``). A start in the past (at most
    ``max_age_s``) is placed there too and the part before now dropped; if it does not meet the
    reference at now (within ``jump_tolerance``), the reference goes from its state at now to the
    next point it can reach at that point's time within the limits instead, or, where it can reach
    none, to the last point as a goal (a controller that joins a running scenario late). A goal (one
    point at 0) is a move planned within the limits (:func:`plan_move`). Nothing changes when the
    trajectory is refused.
    """
    check_points(traj, limits, allow_steps=allow_steps)
    start_ns = now_ns if traj.start_ns is None else int(traj.start_ns)
    if start_ns < now_ns and (now_ns - start_ns) / NS_PER_S > max_age_s:
        raise TrajectoryRefused(f"{traj.joint}: the trajectory starts {(now_ns - start_ns) / NS_PER_S:.3f} s "
                                "in "
                                f"the past (more than {max_age_s:g} s): check the sender's clock")
    now_s = _ns_to_s(now_ns)
    final = traj.points[-1].position
    if traj.is_goal:
        ts_s = _ns_to_s(max(start_ns, now_ns))
        seg = plan_move(ts_s, timeline.state(ts_s), final, limits)
        check_segments(traj.joint, [seg], limits)
        timeline.replace_from(ts_s, [Piece(seg.t0, seg.t1, seg)], final)
        return ts_s
    if start_ns >= now_ns:
        start_s = _ns_to_s(start_ns)
        here = timeline.state(start_s)
        first = traj.points[0]
        if first.t_ns == 0 and abs(first.position - here.position) > jump_tolerance and not allow_steps:
            raise TrajectoryRefused(f"{traj.joint}: the first point ({first.position:g}) is "
                                    f"{abs(first.position - here.position):.4g} from the reference "
                                    f"({here.position:g}) at the trajectory's start: a step (give it a later "
                                    "time_from_start, or send a goal)")
        pieces = _pieces_from(traj, start_ns, here)
        check_segments(traj.joint, [pc.segment for pc in pieces], limits)
        timeline.replace_from(start_s, pieces, final)
        return start_s
    # a start in the past
    abs_ns = [start_ns + p.t_ns for p in traj.points]
    here = timeline.state(now_s)
    if abs_ns[-1] <= now_ns:   # it has ended: its last point is where the arm should be
        if abs(final - here.position) <= jump_tolerance and here.velocity == 0.0:
            return now_s        # the reference is there already: nothing changes
        seg = plan_move(now_s, here, final, limits)
        check_segments(traj.joint, [seg], limits)
        timeline.replace_from(now_s, [Piece(seg.t0, seg.t1, seg)], final)
        return now_s
    pieces = _pieces_from(traj, start_ns, timeline.state(_ns_to_s(start_ns)))
    if abs(_value_at(pieces, now_s, final) - here.position) <= jump_tolerance:
        pieces = [Piece(max(pc.start, now_s), pc.end, pc.segment) for pc in pieces if pc.end > now_s]
    else:   # from the reference now to the next point it can reach in time (a late joiner catches up)
        # the trajectory's own point-to-point pieces still ahead must be within the limits, as always
        first_lead_in = traj.points[0].t_ns != 0
        check_segments(traj.joint, [pc.segment for pc in pieces[int(first_lead_in):] if pc.end > now_s],
                       limits)
        later = tuple(TrajectoryPoint(t - now_ns, p.position, p.velocity, p.acceleration)
                      for t, p in zip(abs_ns, traj.points, strict=True) if t > now_ns)
        pieces = None
        for j in range(len(later)):
            # the lead-in to point j depends on that point alone: build the rest only for the one taken
            lead_in = _pieces_from(AxisTrajectory(traj.joint, now_ns, later[j:j + 1]), now_ns, here)[0]
            try:
                check_segments(traj.joint, [lead_in.segment], limits)
            except TrajectoryRefused:
                continue   # that point comes too soon for the limits: the next one
            pieces = _pieces_from(AxisTrajectory(traj.joint, now_ns, later[j:]), now_ns, here)
            break
        if pieces is None:   # none in time: a move within the limits to the last point (at rest)
            seg = plan_move(now_s, here, final, limits)
            pieces = [Piece(seg.t0, seg.t1, seg)]
    check_segments(traj.joint, [pc.segment for pc in pieces if pc.end > now_s], limits)
    timeline.replace_from(now_s, pieces, final)
    return now_s


def stop(timeline: Timeline, now_ns: int, limits: AxisLimits) -> float:
    """Stop smoothly from the reference state at ``now_ns`` (motion disabled); returns the end time, s."""
    ts_s = _ns_to_s(now_ns)
    seg = plan_stop(ts_s, timeline.state(ts_s), limits)
    timeline.replace_from(ts_s, [Piece(seg.t0, seg.t1, seg)], seg.p1)
    return seg.t1


# --- sampling on the control grid --------------------------------------------------------------
class GridSampler:
    """Positions and velocities of a timeline on the grid ``t_n = n period_ns`` (ns from the origin).

    Evaluated a chunk at a time (vectorised) and cached until the timeline changes; ``window(k)``
    is the preview ``t_k .. t_k + preview Ts`` (a view). The offline loop and the node both read
    the reference here, so their references are the same floats.
    """

    CHUNK = 4096

    def __init__(self, timeline: Timeline, period_ns: int, preview: int):
        self.timeline = timeline
        self.period_ns = int(period_ns)
        self.preview = int(preview)
        self._k0 = 0
        self._pos = np.empty(0)
        self._vel = np.empty(0)
        self._version = -1

    def _fill(self, k: int) -> None:
        n = max(self.CHUNK, 4 * (self.preview + 1))
        grid = np.arange(k, k + n, dtype=np.int64) * self.period_ns
        self._pos, self._vel, _ = self.timeline.sample(grid * 1e-9)
        self._pos = np.ascontiguousarray(self._pos)
        self._k0 = k
        self._version = self.timeline.version

    def _ensure(self, k: int) -> int:
        i = k - self._k0
        if self._version != self.timeline.version or i < 0 or i + self.preview + 1 > self._pos.size:
            self._fill(k)
            i = 0
        return i

    def window(self, k: int) -> np.ndarray:
        """Reference positions at t_k .. t_k + preview Ts (rad or m)."""
        i = self._ensure(k)
        return self._pos[i: i + self.preview + 1]

    def velocity(self, k: int) -> float:
        """Reference velocity at t_k (rad/s or m/s)."""
        i = self._ensure(k)
        return float(self._vel[i])

    def at_ns(self, t_ns: int) -> tuple[np.ndarray, float]:
        """Preview and velocity at a time off the grid (``t_ns`` from the origin)."""
        times = (t_ns + np.arange(self.preview + 1, dtype=np.int64) * self.period_ns) * 1e-9
        pos, vel, _ = self.timeline.sample(times)
        return pos, float(vel[0])
