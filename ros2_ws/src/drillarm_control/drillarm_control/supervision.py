"""Supervision of one axis loop: what controller_node does at each control step apart from ROS I/O.

Pure Python (no rclpy), so it is unit-tested without DDS (test/test_supervision.py). The node
(controller_node.py) adapts topics and parameters around it; the graph contract it serves is
docs/SPEC.md 8, the reference handling SPEC 4.6.

One :meth:`AxisSupervisor.step` per sample set answered:

1. Judge the input. A non-finite measurement, or an implausible one (position outside the axis
   range by more than ``POSITION_MARGIN`` of the range, a chamber pressure outside
   ``PRESSURE_RANGE_PA``), is rejected and counted; stale input (no fresh sample within the node's
   ``stale_timeout_s``) is judged by the node, which knows the wall clock, and passed in.
2. Good input: ``ReferenceSet.begin_step`` (the axis's reference starts at the first good
   measurement; queued trajectories are spliced in) and its refusals are handed to the node.
3. Once the reference has started: ``AxisReference.preview`` (r_k .. r_k+Np), clipped to the axis
   range [y_min, y_max] (counted; reported the first time).
4. Bad input: u = 0 A and the controller is marked for a reset; entering a bad state (or another
   bad reason) is an event, a stale episode is counted once. Good input after bad or after a new
   controller: the controller is re-initialised from the current measurement (bumpless restart:
   u starts from 0 A, rate-limited by du_max) and counted as a reset; leaving a bad state is an
   event.
5. Samples skipped since the controller's last step (real time: it answers the newest sample and
   drops those that came while it was busy), up to ``MAX_HELD_S``: the controller's model
   runs over them with the command the plant held (``hold``, where the controller has one: ESO +
   MPC; SPEC 9.3). Then the controller step; its solve time is summed, and in lockstep a solve
   longer than the period is a deadline miss (in real time the node counts misses from the
   response time). A non-finite u is replaced by 0 A and counted.

Events are handed to the node's listener at the moment they happen (the node logs them and
publishes /diagnostics then, with the counters of that moment) and returned in the
:class:`StepResult` too.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from drillarm_msgs_py.diagnostics import ControllerStatus
from drillarm_msgs_py.timing import DelayStats

from .axis_reference import AxisReference, ReferenceSet
from .base import StepDiagnostics

_NO_STEP = StepDiagnostics()
"""What the diagnostics show before the controller's first step."""

POSITION_MARGIN = 0.1
"""A measured position more than this fraction of the axis range outside the range is rejected."""
PRESSURE_RANGE_PA = (-10.0e6, 50.0e6)
"""Plausible chamber-pressure readings, Pa: up to twice the 25 MPa transducer range of SPEC 2.6;
below 0 because the plant model has no cavitation (a locked actuator pulled by its load reads a
negative chamber pressure), so only far below 0 is a broken line."""


MAX_HELD_S = 0.02
"""Skipped samples are run over with the held command only for gaps up to this long (SPEC 9.3), s:
20 periods at 1 kHz, under the plant's default watchdog (50 ms), after which it may have centred
the valve and the held command is no longer known; a loop on a busy machine skips 1-3 in a row."""


def max_held_periods(period_ns: int) -> int:
    """The longest gap of skipped samples (periods) run over with the held command (MAX_HELD_S)."""
    return int(MAX_HELD_S * 1e9 + 0.5) // period_ns if period_ns > 0 else 0


class InputFault(Enum):
    """Why an axis is in the bad-input state (0 A). The value is the text of the log and of the
    diagnostics message."""

    NONFINITE = "non-finite measurement"
    IMPLAUSIBLE = "implausible measurement"
    STALE_SENSOR = "stale sensor"
    STALE_PRESSURE = "stale pressure"
    MODE_MISMATCH = "clock_mode mismatch with the plant"
    """Set by the node when it refuses to control (SPEC 8, mode agreement), not by a step."""

    @property
    def stale(self) -> bool:
        """No fresh sample (counted in ``stale_events``)."""
        return self is InputFault.STALE_SENSOR or self is InputFault.STALE_PRESSURE


class EventKind(Enum):
    """What the node must log (and report) after or during a step."""

    ENTERED_BAD = "entered_bad"
    """Input became bad, or bad for another reason: ``fault``, ``detail``; 0 A until it is good."""
    RECOVERED = "recovered"
    """Good input after a bad state: the controller was re-initialised from the measurement."""
    CLIPPED_FIRST_TIME = "clipped_first_time"
    """The reference left the axis range for the first time (later clips are only counted)."""
    REFUSALS = "refusals"
    """``ReferenceSet.take_refusals`` after begin_step: ``refusals``, (axes, reason) pairs."""


@dataclass(frozen=True, slots=True)
class Event:
    kind: EventKind
    fault: InputFault | None = None
    detail: str = ""
    refusals: tuple[tuple[tuple[str, ...], str], ...] = ()


@dataclass(slots=True)
class StepResult:
    """What the node publishes for the sample: ``u`` (A) on valve_current, ``ref[0]`` and
    ``velocity`` on reference (None before the reference has started); ``events`` as handed to the
    listener."""

    u: float
    ref: np.ndarray | None
    velocity: float | None
    events: tuple[Event, ...]


@dataclass(slots=True)
class AxisCounters:
    """Run-long counters of one axis; the names are the /diagnostics keys (``diagnostic_values``)."""

    steps: int = 0
    """Controller steps (good input)."""
    rejected_nonfinite: int = 0
    rejected_out_of_range: int = 0
    stale_events: int = 0
    """Stale episodes (entered, not per period)."""
    reference_clipped: int = 0
    """Steps whose reference preview was clipped to the axis range."""
    nonfinite_outputs: int = 0
    resets: int = 0
    """Controller (re-)initialisations from the measurement."""
    solve_time_sum_s: float = 0.0
    solve_time_max_s: float = 0.0
    deadline_misses: int = 0
    """Lockstep: solves longer than the period; real time (counted by the node): samples not
    answered within one period of their arrival."""
    no_new_sample_ticks: int = 0
    """Real time: ticks without a new sample (the plant holds the last command)."""
    late_answers: int = 0
    """Real time: samples answered on arrival, after their tick."""
    skipped_samples: int = 0
    """Real time: samples never answered (a newer one came first)."""
    off_grid_samples: int = 0
    """Lockstep: sample stamps that are not a multiple of the control period."""
    response: DelayStats = field(default_factory=DelayStats)
    """Real time: sample arrival -> command published, s."""

    @property
    def rejected_inputs(self) -> int:
        return self.rejected_nonfinite + self.rejected_out_of_range


_GOOD: tuple[InputFault | None, str] = (None, "")


class AxisSupervisor:
    """The supervision of one axis (module docstring): judge, reference, reset, step, guard, count.

    ``y_min``, ``y_max``: the axis range (rad or m), for the plausibility check and the reference
    clip. ``lockstep``: count a solve longer than the period as a deadline miss. The controller
    comes with :meth:`install`, the reference set (shared by the axes of the node) with
    :meth:`attach`.
    """

    def __init__(self, name: str, y_min: float, y_max: float, *, lockstep: bool = True):
        self.name = name
        self.y_min, self.y_max = y_min, y_max
        m = POSITION_MARGIN * (y_max - y_min)
        self.y_lo, self.y_hi = y_min - m, y_max + m   # plausible measured positions
        self.lockstep = lockstep
        self.ctrl = None
        self.period_ns = 0
        self.refs: ReferenceSet | None = None
        self.ref: AxisReference | None = None
        self.need_reset = True
        self.fault: InputFault | None = None
        """The current bad-input state (None: good)."""
        self.counters = AxisCounters()
        self.last_diag: StepDiagnostics | None = None   # the controller's record once it has stepped
        """The controller's diagnostics after its latest step."""
        self._stepped_ns: int | None = None   # the sample time of the controller's last step, ns
        self._max_held = 0                    # max_held_periods(period_ns), set by install
        self.last_u = 0.0
        """The latest command, A."""

    def install(self, ctrl, period_ns: int) -> None:
        """A new controller (start, or parameters changed at run time) for period ``period_ns``;
        it is initialised from the next good measurement, and the reference is re-timed to it."""
        self.ctrl = ctrl
        self.period_ns = period_ns
        self._max_held = max_held_periods(period_ns) if hasattr(ctrl, "hold") else 0
        if self.ref is not None:
            self.ref.retime(period_ns, ctrl.preview)
        self.need_reset = True

    def attach(self, refs: ReferenceSet) -> None:
        """The reference set the axis's reference (``refs[name]``) belongs to."""
        self.refs = refs
        self.ref = refs[self.name]

    def set_fault(self, fault: InputFault) -> None:
        """Mark the axis bad for a reason outside its input (the node refusing to control)."""
        self.fault = fault

    def judge(self, y: float, p1: float, p2: float) -> tuple[InputFault | None, str]:
        """(fault, detail) of a measurement (position rad or m, pressures Pa); (None, '') if good.
        Counts nothing."""
        if not (math.isfinite(y) and math.isfinite(p1) and math.isfinite(p2)):
            return InputFault.NONFINITE, f"position {y!r}, p1 {p1!r}, p2 {p2!r}"
        lo, hi = PRESSURE_RANGE_PA
        if not (self.y_lo <= y <= self.y_hi and lo <= p1 <= hi and lo <= p2 <= hi):
            return InputFault.IMPLAUSIBLE, (f"position {y!r} (plausible {self.y_lo:g}..{self.y_hi:g}), "
                                            f"p1 {p1!r}, p2 {p2!r} (plausible {lo:g}..{hi:g} Pa)")
        return _GOOD

    def step(self, t_ref_ns: int, y: float, p1: float, p2: float, stale: InputFault | None = None,
             detail: str = "", on_event: Callable[[Event], None] | None = None) -> StepResult:
        """One control step for the sample at reference time ``t_ref_ns`` (ns from the stamp origin).

        ``y`` (rad or m), ``p1``, ``p2`` (Pa): the measurement. ``stale``: a stale fault judged by
        the node (then 0 A whatever the measurement), with ``detail`` for the log. ``on_event`` is
        called with each event when it happens (see the module docstring).
        """
        c = self.counters
        events: list[Event] = []

        def emit(ev: Event) -> None:
            events.append(ev)
            if on_event is not None:
                on_event(ev)

        fault = stale
        if fault is None:
            fault, why = self.judge(y, p1, p2)
            if fault is not None:
                detail = why
                if fault is InputFault.NONFINITE:
                    c.rejected_nonfinite += 1
                else:
                    c.rejected_out_of_range += 1
        ref = vel = None
        if fault is None:
            self.refs.begin_step(self.name, t_ref_ns, y)
            refusals = self.refs.take_refusals()
            if refusals:
                emit(Event(EventKind.REFUSALS, refusals=tuple(refusals)))
        if self.ref.started:
            ref, vel = self.ref.preview(t_ref_ns)
            if ref.min() < self.y_min or ref.max() > self.y_max:
                ref = np.clip(ref, self.y_min, self.y_max)
                c.reference_clipped += 1
                if c.reference_clipped == 1:
                    emit(Event(EventKind.CLIPPED_FIRST_TIME))
        if fault is not None:
            u = 0.0
            self.need_reset = True
            if self.fault is not fault:
                if fault.stale:
                    c.stale_events += 1
                self.fault = fault
                emit(Event(EventKind.ENTERED_BAD, fault, detail))
        else:
            if self.need_reset:
                self.ctrl.reset(y, p1, p2)  # bumpless (re)start from the current measurement
                self.need_reset = False
                c.resets += 1
                if self.fault is not None:
                    self.fault = None
                    emit(Event(EventKind.RECOVERED))
            elif self._stepped_ns is not None and self.period_ns > 0:
                held = (t_ref_ns - self._stepped_ns) // self.period_ns - 1
                if 0 < held <= self._max_held:
                    self.ctrl.hold(held)   # the samples in between were skipped (SPEC 9.3)
            u = self.ctrl.step(y, p1, p2, ref)
            self._stepped_ns = t_ref_ns
            d = self.ctrl.diagnostics
            self.last_diag = d
            st = d.solve_time_s
            c.solve_time_sum_s += st
            c.solve_time_max_s = max(c.solve_time_max_s, st)
            if self.lockstep and st > self.period_ns * 1e-9:
                c.deadline_misses += 1
            if not math.isfinite(u):
                c.nonfinite_outputs += 1
                u = 0.0
            c.steps += 1
        self.last_u = u
        return StepResult(u, ref, vel, tuple(events))

    def diagnostic_level(self) -> tuple[str, str]:
        """(level, message) of the axis's /diagnostics status: ERROR while bad, WARN before the first
        step or after a clip, a non-finite output, an off-grid sample or a controller status other than
        ok."""
        c = self.counters
        status = self.last_diag.status if self.last_diag is not None else ControllerStatus.OK
        if self.fault is not None:
            return "ERROR", self.fault.value + ": valve command 0 A"
        if c.steps == 0:
            return "WARN", "waiting for samples"
        if (status not in (ControllerStatus.OK, None) or c.reference_clipped or c.nonfinite_outputs
                or c.off_grid_samples):
            return "WARN", f"controller status {status}"
        return "OK", "ok"

    def diagnostic_values(self, controller: str, kind: str, trajectory: dict,
                          response: bool) -> dict:
        """The key/values of the axis's /diagnostics status (SPEC 8), in the order published.

        ``controller``, ``kind``: the configuration's name and kind; ``trajectory``: the trajectory
        status values (published as ``trajectory.<key>``); ``response``: add the response-time
        summary (real time).
        """
        c = self.counters
        d = self.last_diag if self.last_diag is not None else _NO_STEP
        status = d.status
        return {"controller": controller, "kind": kind, "steps": c.steps,
                "solve_time_s": float(d.solve_time_s),
                "solve_time_mean_s": c.solve_time_sum_s / c.steps if c.steps else 0.0,
                "solve_time_max_s": c.solve_time_max_s, "solver_status": d.qp_status or str(status),
                "controller_status": str(status), "fallbacks": int(d.fallbacks),
                "deadline_misses": c.deadline_misses, "rejected_inputs": c.rejected_inputs,
                "rejected_nonfinite": c.rejected_nonfinite, "rejected_out_of_range": c.rejected_out_of_range,
                "stale_events": c.stale_events, "reference_clipped": c.reference_clipped,
                "nonfinite_outputs": c.nonfinite_outputs, "resets": c.resets,
                "no_new_sample_ticks": c.no_new_sample_ticks, "late_answers": c.late_answers,
                "skipped_samples": c.skipped_samples,
                "off_grid_samples": c.off_grid_samples, "last_command_A": float(self.last_u),
                **{f"trajectory.{k}": v for k, v in trajectory.items()},
                **(c.response.summary("response_time") if response else {})}
