"""Reference trajectories (drillarm_control.trajectory, SPEC 4.6): pure tests, no DDS.

Margins: a "continuous" reference changes by at most v_max Ts + a small slack per period
(the speed limit of the axis over one period); limits are checked with the module's own
relative slack LIMIT_SLACK.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from drillarm_control.trajectory import (
    LIMIT_SLACK,
    AxisLimits,
    AxisTrajectory,
    GridSampler,
    Interp,
    Segment,
    Timeline,
    TrajectoryPoint,
    TrajectoryRefused,
    plan_move,
    splice,
    stop,
)
from drillarm_plant.scenarios import list_scenarios, load_scenario

LIM = AxisLimits(0.0, 2.0, 0.4, 0.8)
TS_NS = 1_000_000
S = 1_000_000_000


def _traj(points, start_ns=None, joint="slew"):
    return AxisTrajectory(joint, start_ns, tuple(TrajectoryPoint(*p) for p in points))


def _grid(tl, t0_s, t1_s, step_s=1e-3):
    t = np.arange(t0_s, t1_s, step_s)
    return t, *tl.sample(t)


@pytest.mark.parametrize("name", list_scenarios())
def test_scenario_as_trajectory_is_the_scenario_reference_bit_for_bit(name):
    sc = load_scenario(name)
    for axis, ax in sc.axes.items():
        tl = Timeline(ax.initial)
        splice(tl, _traj(ax.trajectory_points(), 0, axis), 0, AxisLimits(-10, 10, 10.0, 1e3),
               allow_steps=True)
        n = int(round(sc.duration_s * 1e3)) + 30
        gs = GridSampler(tl, TS_NS, 20)
        got = np.array([gs.window(k)[0] for k in range(n)])
        t = (np.arange(n, dtype=np.int64) * TS_NS) * 1e-9
        want_p, want_v = ax.reference(t)
        assert np.array_equal(got, want_p)
        assert np.array_equal(np.array([gs.velocity(k) for k in range(n)]), want_v)
        # the preview window is the same floats as sampling the later grid points
        k = n // 2
        assert np.array_equal(gs.window(k), np.asarray(ax.reference(t[k:k + 21])[0]))


@pytest.mark.parametrize("kind, pts", [
    (Interp.LINEAR, [(0, 0.5), (S, 0.6)]),
    (Interp.CUBIC, [(0, 0.5, 0.0), (S, 0.6, 0.05), (2 * S, 0.7, 0.0)]),
    (Interp.QUINTIC, [(0, 0.5, 0.0, 0.0), (S, 0.6, 0.1, 0.0), (2 * S, 0.7, 0.0, 0.0)]),
])
def test_interpolation_passes_through_the_points_with_their_derivatives(kind, pts):
    tl = Timeline(0.5)
    splice(tl, _traj(pts, 0), 0, AxisLimits(0, 2, 1.0, 10.0))
    assert all(pc.segment.kind in (kind, Interp.HOLD) for pc in tl.pieces)
    for t_ns, *rest in pts:
        st = tl.state(t_ns / S)
        assert st.position == pytest.approx(rest[0], abs=1e-12)
        if kind is not Interp.LINEAR and len(rest) > 1:
            assert st.velocity == pytest.approx(rest[1], abs=1e-9)
    # the velocity is the derivative of the position (central differences, h = 1e-6 s)
    t = np.linspace(0.01, 1.99, 50)
    h = 1e-6
    p_hi, _, _ = tl.sample(t + h)
    p_lo, _, _ = tl.sample(t - h)
    _, v, _ = tl.sample(t)
    assert np.allclose((p_hi - p_lo) / (2 * h), v, atol=1e-6)


def test_quintic_hermite_derivatives_are_consistent():
    seg = Segment(1.0, 3.0, Interp.QUINTIC, 0.2, 0.9, 0.1, -0.05, 0.02, 0.03)
    t = np.linspace(1.001, 2.999, 200)
    h = 1e-6
    p, v, a = seg.evaluate(t)
    ph, vh, _ = seg.evaluate(t + h)
    pl, vl, _ = seg.evaluate(t - h)
    assert np.allclose((ph - pl) / (2 * h), v, atol=1e-6)
    assert np.allclose((vh - vl) / (2 * h), a, atol=1e-5)
    p0, v0, a0 = seg.evaluate(np.array([1.0]))
    p1, v1, a1 = seg.evaluate(np.array([3.0]))
    assert (p0[0], v0[0], a0[0]) == pytest.approx((0.2, 0.1, 0.02), abs=1e-12)
    assert (p1[0], v1[0], a1[0]) == pytest.approx((0.9, -0.05, 0.03), abs=1e-12)


@pytest.mark.parametrize("cut_s", [0.3, 1.0, 1.7, 2.5])
def test_a_trajectory_replaced_in_the_middle_of_a_move_gives_a_continuous_reference(cut_s):
    tl = Timeline(0.5)
    splice(tl, _traj([(0, 0.5, 0.0, 0.0), (3 * S, 1.0, 0.0, 0.0)], 0), 0, LIM)
    before = tl.state(cut_s)
    # a new target from the cut on: the first point is 2 s later
    splice(tl, _traj([(2 * S, 0.7, 0.0, 0.0)], int(cut_s * S)), int(cut_s * S), LIM)
    after = tl.state(cut_s)
    assert after.position == pytest.approx(before.position, abs=1e-12)
    assert after.velocity == pytest.approx(before.velocity, abs=1e-9)
    t, p, v, a = _grid(tl, 0.0, 6.0)
    assert np.max(np.abs(np.diff(p))) <= LIM.v_max * 1e-3 * (1 + LIMIT_SLACK) + 1e-12
    assert np.max(np.abs(v)) <= LIM.v_max * (1 + LIMIT_SLACK)
    assert p[-1] == 0.7


def test_the_reference_before_the_splice_is_kept_and_the_end_is_held():
    tl = Timeline(0.5)
    splice(tl, _traj([(0, 0.5, 0.0, 0.0), (3 * S, 1.0, 0.0, 0.0)], 0), 0, LIM)
    ref = tl.sample(np.arange(0.0, 1.0, 1e-3))[0]
    splice(tl, _traj([(2 * S, 0.7, 0.0, 0.0)], S), S, LIM)
    assert np.array_equal(tl.sample(np.arange(0.0, 1.0, 1e-3))[0], ref)
    assert tl.state(100.0).position == 0.7 and tl.state(100.0).velocity == 0.0


@pytest.mark.parametrize("target", [0.0, 0.4, 1.99, 2.0])
@pytest.mark.parametrize("moving", [False, True])
def test_a_goal_is_a_move_within_the_limits_that_ends_at_rest_on_the_target(target, moving):
    tl = Timeline(1.0)
    now = 0
    if moving:
        splice(tl, _traj([(0, 1.0, 0.0, 0.0), (6 * S, 1.6, 0.0, 0.0)], 0), 0, LIM)
        now = 3 * S
    before = tl.state(now / S)
    splice(tl, _traj([(0, target)]), now, LIM)
    after = tl.state(now / S)
    assert after.position == pytest.approx(before.position, abs=1e-12)
    assert after.velocity == pytest.approx(before.velocity, abs=1e-9)
    t, p, v, a = _grid(tl, now / S, tl.end_s + 1.0)
    assert np.max(np.abs(v)) <= LIM.v_max * (1 + LIMIT_SLACK)
    assert np.max(np.abs(a)) <= LIM.a_max * (1 + LIMIT_SLACK)
    assert p[-1] == target and v[-1] == 0.0
    assert LIM.y_min <= p.min() and p.max() <= LIM.y_max


def test_a_rest_to_rest_goal_takes_the_shortest_time_the_limits_allow():
    seg = plan_move(0.0, Timeline(0.0).state(0.0), 0.8, LIM)
    # 1.875 d / v_max = 3.75 s, sqrt(5.77 d / a_max) = 2.4 s: the speed limit decides
    assert seg.t1 == pytest.approx(1.875 * 0.8 / LIM.v_max)


def test_a_stop_comes_to_rest_within_the_limits():
    tl = Timeline(0.5)
    splice(tl, _traj([(0, 0.5, 0.0, 0.0), (5 * S, 1.5, 0.0, 0.0)], 0), 0, LIM)
    now_s = 2.5   # mid-move, near the peak speed
    v_now = tl.state(now_s).velocity
    assert v_now > 0.5 * LIM.v_max
    end = stop(tl, int(now_s * S), LIM)
    t, p, v, a = _grid(tl, now_s, end + 1.0)
    assert np.max(np.abs(a)) <= LIM.a_max * (1 + LIMIT_SLACK)
    assert np.max(np.abs(v)) <= abs(v_now) + 1e-12
    assert v[-1] == 0.0 and p[-1] < 1.5
    assert p[0] == pytest.approx(tl.state(now_s).position)


@pytest.mark.parametrize("points, start, now, why", [
    ([(0, math.nan)], None, 0, "non-finite"),
    ([(0, 0.5), (S, math.inf)], 0, 0, "non-finite"),
    ([(0, 0.5, math.nan)], None, 0, "non-finite"),
    ([(S, 0.6), (S, 0.7)], 0, 0, "does not increase"),
    ([(2 * S, 0.6), (S, 0.7)], 0, 0, "does not increase"),
    ([(S, 2.5)], 0, 0, "outside the axis limits"),
    ([(S, -0.1)], 0, 0, "outside the axis limits"),
    ([(S, 1.5)], 0, 0, "speed"),                          # 1 rad in 1 s, linear: 1 rad/s > 0.4
    ([(S // 2, 0.6, 0.0), (S, 0.5, 0.0)], 0, 0, "acceleration"),
    ([(S, 0.6, 0.5)], 0, 0, "velocity"),
    ([(S, 0.6, 0.1)], 0, 0, "at rest"),
    ([(S, 0.6)], 0, 10 * S, "in the past"),
    ([(0, 0.9), (S, 0.9)], None, 0, "a step"),
    ([], None, 0, "no points"),
])
def test_bad_trajectories_are_refused_with_the_reason_and_change_nothing(points, start, now, why):
    tl = Timeline(0.5)
    splice(tl, _traj([(0, 0.5, 0.0, 0.0), (4 * S, 0.8, 0.0, 0.0)], 0), 0, LIM)
    before = (list(tl.pieces), tl.final, tl.version)
    with pytest.raises(TrajectoryRefused, match=why):
        splice(tl, _traj(points, start), now, LIM, max_age_s=1.0)
    assert (tl.pieces, tl.final, tl.version) == before


def test_a_start_in_the_past_within_the_tolerance_continues_from_now_without_a_jump():
    tl = Timeline(0.5)
    now = 3 * S
    here = tl.state(3.0)
    splice(tl, _traj([(0, 0.5, 0.0, 0.0), (5 * S, 0.8, 0.0, 0.0)], 0), now, LIM, max_age_s=10.0)
    assert tl.state(3.0).position == pytest.approx(here.position, abs=1e-12)
    assert tl.state(5.0).position == 0.8


def test_steps_only_when_allowed():
    tl = Timeline(0.2)
    splice(tl, _traj([(0, 0.2, 0.0, 0.0), (S // 5, 0.2, 0.0, 0.0), (S // 5, 0.3, 0.0, 0.0)], 0), 0, LIM,
           allow_steps=True)
    assert tl.state(0.199).position == 0.2 and tl.state(0.2).position == 0.3


def test_the_grid_sampler_follows_a_splice():
    tl = Timeline(0.5)
    gs = GridSampler(tl, TS_NS, 10)
    assert np.all(gs.window(100) == 0.5)
    splice(tl, _traj([(S, 0.6)]), 50 * TS_NS, LIM)
    w = gs.window(100)
    assert w[0] == tl.state(0.1).position and w[0] > 0.5


@pytest.mark.parametrize("t_join_s", [1.0, 6.5, 13.0])
def test_a_scenario_resent_to_a_running_controller_changes_nothing_and_a_new_one_joins(t_join_s):
    """What the plant's scenario player sends when a subscriber joins a running lockstep scenario
    (drillarm_plant.scenario_player.resend_messages: stamp 1 ns, the points from then on): a controller
    that follows the scenario keeps its reference to the last bit; one that joins then (holding a measured
    position 2 mrad off, more than the tolerance) goes from there to the scenario's next point without a
    jump."""
    from drillarm_msgs_py import conversions as cv
    from drillarm_plant.scenario_player import resend_messages

    ax = load_scenario("paper_slew").axes["slew"]
    lim = AxisLimits(0.0, 2.0, 0.2, 0.4)
    (msg,) = resend_messages("paper_slew", "lockstep", 0)
    stamp, joints, pts = cv.trajectory_values(msg)
    resent = _traj([(t, p[0], v[0], a[0]) for t, p, v, a in pts], stamp)
    running = Timeline(ax.initial)
    splice(running, _traj(ax.trajectory_points(), None), 0, lim)
    now = int(t_join_s * S) + 20 * TS_NS
    t = np.arange(0.0, 31.0, 1e-3)
    before = running.sample(t)[0]
    splice(running, resent, now, lim, jump_tolerance=1e-3, max_age_s=math.inf)
    assert np.array_equal(running.sample(t)[0], before)
    y_join = float(ax.reference(now / S)[0]) + 2e-3
    joined = Timeline(y_join)
    splice(joined, resent, now, lim, jump_tolerance=1e-3, max_age_s=math.inf)
    assert joined.state(now / S).position == pytest.approx(y_join, abs=1e-12)
    p = joined.sample(np.arange(now / S, 31.0, 1e-3))[0]
    assert np.max(np.abs(np.diff(p))) <= lim.v_max * 1e-3 * (1 + LIMIT_SLACK)
    assert p[-1] == ax.targets[-1]


@pytest.mark.parametrize("t_join_s, y_join, expect_end_s", [
    (11.98, 0.5, 22.0),    # the move's end (1.0 rad at 12 s) is out of reach: to the next point it can meet
    (29.98, 0.9, None),    # the last move's end is out of reach and nothing follows: a goal to the last point
])
def test_a_late_joiner_that_cannot_meet_the_next_point_in_time_catches_up_within_the_limits(
        t_join_s, y_join, expect_end_s):
    """The scenario re-sent to a controller that comes up just before a move ends, holding a position far
    from the scenario's (a restarted controller_node; the plant re-sends the rest of its scenario): it is
    not refused (the next point cannot be met in time within the limits); the reference goes within the
    limits to the first later point it can meet at that point's time, or, where there is none, to the last
    point as a move planned within the limits (SPEC 4.6), without a jump, and ends on the scenario's."""
    from drillarm_msgs_py import conversions as cv
    from drillarm_plant.scenario_player import resend_messages

    ax = load_scenario("paper_slew").axes["slew"]
    lim = AxisLimits(0.0, 2.0, 0.2, 0.4)
    now = int(t_join_s * S)
    (msg,) = resend_messages("paper_slew", "lockstep", now - 20 * TS_NS)
    stamp, _, pts = cv.trajectory_values(msg)
    resent = _traj([(t, p[0], v[0], a[0]) for t, p, v, a in pts], stamp)
    # the old rule (to the next point at its time) is beyond the limits here
    with pytest.raises(TrajectoryRefused, match="speed"):
        later = [(t + stamp - now, p[0], v[0], a[0]) for t, p, v, a in pts if t + stamp > now]
        splice(Timeline(y_join), _traj(later, None), now, lim)
    joined = Timeline(y_join)
    splice(joined, resent, now, lim, jump_tolerance=1e-3, max_age_s=math.inf)
    t = np.arange(now / S, 45.0, 1e-3)
    p, v, a = joined.sample(t)
    assert p[0] == pytest.approx(y_join, abs=1e-12)
    assert np.max(np.abs(v)) <= lim.v_max * (1 + LIMIT_SLACK)
    assert np.max(np.abs(a)) <= lim.a_max * (1 + LIMIT_SLACK)
    assert np.max(np.abs(np.diff(p))) <= lim.v_max * 1e-3 * (1 + LIMIT_SLACK)
    assert p[-1] == ax.targets[-1]
    if expect_end_s is not None:   # on the scenario's reference from that point on
        after = t >= expect_end_s
        assert np.array_equal(p[after], np.array([ax.reference(x)[0] for x in t[after]]))
