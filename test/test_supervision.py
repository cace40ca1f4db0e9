"""The per-axis supervision of controller_node without DDS (drillarm_control.supervision).

Bad input (non-finite, implausible, stale) gives 0 A and one event per episode, good input after it
a bumpless restart from the measurement; a non-finite controller output gives 0 A; the counters
and the /diagnostics values are the ones controller_node publishes (SPEC 8). A real controller and
a real reference set, built as controller_node builds them; stub controllers only where the real
one cannot produce the case (a non-finite output, a slow solve).
"""
from __future__ import annotations

import math

import pytest
from drillarm_control.axis_reference import AxisReference, ReferenceSet, TrajectoryOptions
from drillarm_control.base import StepDiagnostics
from drillarm_control.configs import load_config, make_controller
from drillarm_control.model import build_model
from drillarm_control.motion import axis_limits, default_motion
from drillarm_control.supervision import (
    POSITION_MARGIN,
    PRESSURE_RANGE_PA,
    AxisSupervisor,
    EventKind,
    InputFault,
)
from drillarm_control.trajectory import AxisTrajectory, TrajectoryPoint

PERIOD_NS = 1_000_000
P0 = 3.5e6  # a plausible chamber pressure, Pa
AXIS = "slew"


class _StubController:
    """The controller interface (preview, reset, step, diagnostics) with a chosen output."""

    preview = 5

    def __init__(self, u: float = 0.0, solve_time_s: float = 0.0):
        self.u = u
        self.diagnostics = StepDiagnostics(solve_time_s=solve_time_s)
        self.resets: list[tuple[float, float, float]] = []

    def reset(self, y, p1, p2):
        self.resets.append((y, p1, p2))

    def step(self, y, p1, p2, ref):
        return self.u


class _Spy:
    """A real controller that records its resets."""

    def __init__(self, ctrl):
        self._c = ctrl
        self.resets: list[tuple[float, float, float]] = []

    def reset(self, y, p1, p2):
        self.resets.append((y, p1, p2))
        self._c.reset(y, p1, p2)

    def __getattr__(self, name):
        return getattr(self._c, name)


def _supervisor(ctrl=None, lockstep: bool = True) -> AxisSupervisor:
    """As controller_node builds an axis: supervisor, controller, reference, reference set."""
    m = build_model(AXIS)
    motion = default_motion(AXIS)
    if ctrl is None:
        ctrl = _Spy(make_controller(AXIS, load_config("pltv_mpc"), period_s=PERIOD_NS * 1e-9))
    sup = AxisSupervisor(AXIS, m.y_min, m.y_max, lockstep=lockstep)
    sup.install(ctrl, PERIOD_NS)
    ref = AxisReference(AXIS, axis_limits(AXIS, motion), motion, PERIOD_NS, ctrl.preview, TrajectoryOptions())
    sup.attach(ReferenceSet({AXIS: ref}))
    return sup


def _y0(sup: AxisSupervisor) -> float:
    return 0.5 * (sup.y_min + sup.y_max)


def _run(sup, k0, n, y, p1=P0, p2=P0, stale=None, seen=None):
    """Steps k0 .. k0+n-1 with one measurement; the commands and the events."""
    us, events = [], []
    for k in range(k0, k0 + n):
        res = sup.step(k * PERIOD_NS, y, p1, p2, stale, "test detail" if stale else "",
                       seen.append if seen is not None else None)
        us.append(res.u)
        events += res.events
    return us, events


def test_nan_input_gives_zero_and_one_bad_event_then_a_bumpless_restart_from_the_measurement():
    sup = _supervisor()
    y0 = _y0(sup)
    _run(sup, 0, 1, y0)
    assert sup.refs.submit({AXIS: AxisTrajectory(AXIS, None, (TrajectoryPoint(0, y0 + 0.3),))}) == ""
    us, ev = _run(sup, 1, 300, y0)   # the axis does not move: the command grows
    assert not ev and abs(us[-1]) > 2 * sup.ctrl.du_max
    assert sup.counters.resets == 1 and sup.ctrl.resets == [(y0, P0, P0)]

    seen = []
    us, ev = _run(sup, 301, 5, math.nan, seen=seen)
    assert us == [0.0] * 5
    assert [e.kind for e in ev] == [EventKind.ENTERED_BAD] and ev[0].fault is InputFault.NONFINITE
    assert ev[0].detail == f"position {math.nan!r}, p1 {P0!r}, p2 {P0!r}" and seen == ev
    c = sup.counters
    assert (c.rejected_nonfinite, c.rejected_out_of_range, c.rejected_inputs, c.stale_events) == (5, 0, 5, 0)
    assert sup.fault is InputFault.NONFINITE and sup.diagnostic_level() == (
        "ERROR", "non-finite measurement: valve command 0 A")
    steps = c.steps

    y1 = y0 + 0.01
    us, ev = _run(sup, 306, 3, y1)
    assert [e.kind for e in ev] == [EventKind.RECOVERED] and sup.fault is None
    assert sup.ctrl.resets[-1] == (y1, P0, P0) and c.resets == 2   # re-initialised from the measurement
    du = sup.ctrl.du_max
    assert abs(us[0]) <= du + 1e-12   # from 0 A, rate-limited
    assert all(abs(b - a) <= du + 1e-12 for a, b in zip(us, us[1:], strict=False))
    assert c.steps == steps + 3


def test_events_reach_the_listener_with_the_counters_of_that_moment():
    sup = _supervisor()
    y0 = _y0(sup)
    _run(sup, 0, 10, y0)
    u_before = sup.last_u
    at = []
    sup.step(10 * PERIOD_NS, math.inf, P0, P0, on_event=lambda e: at.append((e.kind, sup.last_u)))
    steps = sup.counters.steps
    sup.step(11 * PERIOD_NS, y0, P0, P0, on_event=lambda e: at.append((e.kind, sup.counters.steps)))
    # as controller_node has always published /diagnostics for them: before the step's command is set
    assert at == [(EventKind.ENTERED_BAD, u_before), (EventKind.RECOVERED, steps)]


@pytest.mark.parametrize("which", ["position_high", "position_low", "p1_high", "p2_low"])
def test_implausible_measurements_are_rejected_out_of_range(which):
    sup = _supervisor()
    y0 = _y0(sup)
    span = sup.y_max - sup.y_min
    y, p1, p2 = y0, P0, P0
    if which == "position_high":
        y = sup.y_max + 1.5 * POSITION_MARGIN * span
    elif which == "position_low":
        y = sup.y_min - 1.5 * POSITION_MARGIN * span
    elif which == "p1_high":
        p1 = 1.2 * PRESSURE_RANGE_PA[1]
    else:
        p2 = 1.2 * PRESSURE_RANGE_PA[0]
    us, ev = _run(sup, 0, 3, y, p1, p2)
    assert us == [0.0] * 3
    assert [e.kind for e in ev] == [EventKind.ENTERED_BAD] and ev[0].fault is InputFault.IMPLAUSIBLE
    assert "plausible" in ev[0].detail
    c = sup.counters
    assert (c.rejected_out_of_range, c.rejected_nonfinite, c.rejected_inputs, c.steps) == (3, 0, 3, 0)
    assert not sup.ref.started   # no reference from bad data: it starts at the first good measurement
    us, ev = _run(sup, 3, 1, y0)
    assert [e.kind for e in ev] == [EventKind.RECOVERED] and sup.ref.started


def test_a_measurement_just_inside_the_margin_is_controlled():
    sup = _supervisor()
    span = sup.y_max - sup.y_min
    us, ev = _run(sup, 0, 3, sup.y_max + 0.9 * POSITION_MARGIN * span)
    assert sup.counters.rejected_inputs == 0 and sup.counters.steps == 3
    # the reference holds the first measurement, outside the axis range: clipped, reported once
    assert [e.kind for e in ev] == [EventKind.CLIPPED_FIRST_TIME] and sup.counters.reference_clipped == 3
    res = sup.step(3 * PERIOD_NS, sup.y_max, P0, P0)
    assert res.ref.max() == sup.y_max
    assert sup.diagnostic_level() == ("WARN", "controller status ok")


def test_stale_input_gives_zero_and_is_counted_once_per_episode():
    sup = _supervisor()
    y0 = _y0(sup)
    _run(sup, 0, 20, y0)
    us, ev = _run(sup, 20, 7, y0, stale=InputFault.STALE_SENSOR)
    assert us == [0.0] * 7 and [e.kind for e in ev] == [EventKind.ENTERED_BAD]
    assert ev[0].fault is InputFault.STALE_SENSOR and ev[0].detail == "test detail"
    c = sup.counters
    assert c.stale_events == 1 and c.rejected_inputs == 0 and c.steps == 20
    res = sup.step(27 * PERIOD_NS, y0, P0, P0)   # the reference preview goes on while stale
    assert res.ref is not None and [e.kind for e in res.events] == [EventKind.RECOVERED]
    _run(sup, 28, 3, y0, stale=InputFault.STALE_PRESSURE)
    _run(sup, 31, 3, y0, stale=InputFault.STALE_SENSOR)   # another reason: another episode
    assert c.stale_events == 3 and c.resets == 2


def test_a_nonfinite_controller_output_gives_zero_and_is_counted():
    sup = _supervisor(_StubController(u=math.nan))
    us, ev = _run(sup, 0, 4, _y0(sup))
    assert us == [0.0] * 4 and not ev and sup.last_u == 0.0
    c = sup.counters
    assert c.nonfinite_outputs == 4 and c.steps == 4 and sup.fault is None
    assert sup.diagnostic_level() == ("WARN", "controller status ok")
    assert sup.diagnostic_values("x", "eso_mpc", {}, False)["nonfinite_outputs"] == 4


@pytest.mark.parametrize("lockstep", [True, False])
def test_a_solve_longer_than_the_period_is_a_deadline_miss_in_lockstep(lockstep):
    sup = _supervisor(_StubController(u=0.001, solve_time_s=2 * PERIOD_NS * 1e-9), lockstep=lockstep)
    us, _ = _run(sup, 0, 3, _y0(sup))
    assert us == [0.001] * 3
    assert sup.counters.deadline_misses == (3 if lockstep else 0)   # (real time: the node counts them)
    assert sup.counters.solve_time_max_s == 2 * PERIOD_NS * 1e-9


def test_refusals_of_the_reference_set_are_handed_to_the_node():
    sup = _supervisor()
    sup.refs.refuse((AXIS,), "test refusal")
    res = sup.step(0, _y0(sup), P0, P0)
    assert [(e.kind, e.refusals) for e in res.events] == [(EventKind.REFUSALS, (((AXIS,), "test refusal"),))]
    res = sup.step(PERIOD_NS, math.nan, P0, P0)   # bad input: the reference set is not stepped
    sup.refs.refuse((AXIS,), "later")
    res = sup.step(2 * PERIOD_NS, math.nan, P0, P0)
    assert EventKind.REFUSALS not in [e.kind for e in res.events]


DIAG_KEYS = [
    "controller", "kind", "steps", "solve_time_s", "solve_time_mean_s", "solve_time_max_s", "solver_status",
    "controller_status", "fallbacks", "deadline_misses", "rejected_inputs", "rejected_nonfinite",
    "rejected_out_of_range", "stale_events", "reference_clipped", "nonfinite_outputs", "resets",
    "no_new_sample_ticks", "late_answers", "skipped_samples", "off_grid_samples", "last_command_A"]
RESPONSE_KEYS = ["response_time_p50_s", "response_time_p99_s", "response_time_max_s", "response_time_mean_s"]


def test_the_diagnostics_values_have_the_keys_controller_node_publishes():
    sup = _supervisor()
    assert sup.diagnostic_level() == ("WARN", "waiting for samples")
    _run(sup, 0, 10, _y0(sup))
    assert sup.diagnostic_level() == ("OK", "ok")
    traj = {"activity": "holding", "in_position": True}
    v = sup.diagnostic_values("pltv_mpc", "eso_mpc", traj, False)
    assert list(v) == DIAG_KEYS + ["trajectory.activity", "trajectory.in_position"]
    assert (v["controller"], v["kind"], v["steps"], v["resets"]) == ("pltv_mpc", "eso_mpc", 10, 1)
    assert v["solve_time_mean_s"] == pytest.approx(sup.counters.solve_time_sum_s / 10)
    assert v["last_command_A"] == sup.last_u and isinstance(v["last_command_A"], float)
    d = sup.last_diag
    assert v["solver_status"] == (d.qp_status or str(d.status)) and d.qp_status  # the MPC's QP status
    sup.counters.response.add(2e-4)
    v = sup.diagnostic_values("pltv_mpc", "eso_mpc", {}, True)
    assert list(v) == DIAG_KEYS + RESPONSE_KEYS and v["response_time_max_s"] == 2e-4
    assert all(math.isfinite(x) for x in v.values() if isinstance(x, int | float))


def test_the_node_refusing_to_control_shows_as_error():
    sup = _supervisor()
    sup.set_fault(InputFault.MODE_MISMATCH)
    assert sup.diagnostic_level() == ("ERROR", "clock_mode mismatch with the plant: valve command 0 A")
