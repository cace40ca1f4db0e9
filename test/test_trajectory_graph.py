"""The controller takes its targets from the graph (SPEC 4.6), over real DDS with real node processes.

- bolt_pattern's five holes sent to a controller started without a scenario, one goal at a time,
  each after the previous one is reported in position (lockstep and realtime);
- every refusal case through the node: refused with its reason (log, status), the command
  sequence unchanged (lockstep, bit for bit against the offline loop);
- a trajectory replaced in the middle of a move: continuous reference, du within its limit;
- motion disabled in the middle of a move: the reference stops within the axis's limits, a
  trajectory sent then is refused with that reason.

Margins come from the physics: the reference may change by at most v_max Ts per period (plus the
rounding of LIMIT_SLACK); in position means |y - target| within the controller's position
tolerance, judged here again on the true position with the sensor's resolution and noise added.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import rosgraph
from drillarm_bringup.launcher import scenario_controller_params
from drillarm_control.motion import default_motion
from drillarm_control.trajectory import LIMIT_SLACK
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import qos, topics
from drillarm_msgs_py.diagnostics import PLANT_STATUS
from drillarm_msgs_py.types import MESSAGE_TYPES
from drillarm_plant.scenarios import load_scenario
from drillarm_sim.simulate import simulate
from faultkit import DU_MAX, shortfall_of

pytestmark = [pytest.mark.timeout(900), pytest.mark.slow]

PERIOD_NS = 1_000_000
S = 1_000_000_000
RUNAWAY_BOUND = {"slew": 0.1, "pitch": 0.02}
"""No runaway from a hole: a quarter of bolt_pattern's 0.4 rad slew move, a third of its 70 mm pitch move."""


def _holes(name: str = "bolt_pattern") -> list[dict[str, float]]:
    """The scenario's holes: each slew move's target with the pitch reference when it ends."""
    sc = load_scenario(name)
    slew, pitch = sc.axes["slew"], sc.axes["pitch"]
    return [{"slew": m.to, "pitch": float(pitch.reference(m.t1)[0])} for m in slew.moves]


def _status(msgs) -> list[tuple[int, str, dict[str, str]]]:
    out = []
    for arr in msgs:
        for st in arr.status:
            out.append((cv.stamp_to_ns(arr.header.stamp), st.level, cv.diagnostic_values(st)))
    return out


def _counts(msgs) -> tuple[int, int]:
    """(accepted, refused) of the newest trajectory status in ``msgs``."""
    st = _status(msgs[-1:])
    return (int(st[-1][2]["accepted"]), int(st[-1][2]["refused"])) if st else (0, 0)


def _taken_by(status: dict[str, list]):
    """A predicate: the controller has taken the message sent next (accepted or refused it), i.e. the
    newest status of every axis in ``status`` shows other counts than now (rosgraph.send_trajectory
    sends again until it holds)."""
    before = {a: _counts(m) for a, m in status.items()}
    return lambda: all(_counts(m) != before[a] for a, m in status.items())


def _shortfall(diag, axes, ctrl_output: str = "") -> str:
    """Why a realtime run cannot be judged for settling (SPEC 9.2): the controller's own deadline misses
    beyond MAX_MISS_SHARE (a delayed loop can limit-cycle at a hole: README "Sensor and transport
    delay", issue #13), or plant stalls long enough for the controller to declare its input stale
    (it re-initialises from the measurement each time)."""
    last = {}
    for a in axes:
        st = rosgraph.diagnostic_statuses(diag, f"controller_node/{a}")
        if not st:
            return f"{a}: no controller diagnostics"
        last[a] = st[-1][2]
    short = shortfall_of(last)
    stalls = ctrl_output.count("stale sensor")
    if not short and stalls:
        short = (f"the plant's samples stalled {stalls} times for longer than the controller's stale "
                 "timeout (it re-initialised each time): settling not judged (safety asserted)")
    return short


def readme_message():
    """The message of the README's ``ros2 topic pub --once`` example, built from its YAML as the CLI does
    (the topic and the type from the same line)."""
    import importlib
    import re

    import yaml

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    m = re.search(r'^ros2 topic pub --once (\S+) (\S+) "(.*)"$', text, flags=re.M)
    assert m, "README has no ros2 topic pub example"
    topic, type_name, body = m.groups()
    assert topic == topics.TRAJECTORY

    def build(type_name: str, values: dict):
        pkg, _, name = type_name.split("/")
        msg = getattr(importlib.import_module(f"{pkg}.msg"), name)()
        types = msg.get_fields_and_field_types()
        for key, v in values.items():
            t = types[key]
            if t.startswith("sequence<") and "/" in t:
                inner = t[len("sequence<"):-1]
                inner = inner if inner.count("/") == 2 else inner.replace("/", "/msg/")
                setattr(msg, key, [build(inner, x) for x in v])
            elif isinstance(v, dict):
                inner = t if t.count("/") == 2 else t.replace("/", "/msg/")
                setattr(msg, key, build(inner, v))
            else:
                setattr(msg, key, v)
        return msg
    return build(type_name, yaml.safe_load(body))


def _stamp(msg) -> int:
    return cv.stamp_to_ns(msg.header.stamp)


STALL_S = 5.0
"""Realtime: this process has stopped receiving from the graph when the newest /diagnostics message it
holds (the nodes publish theirs at 10 Hz) is older than this on the wall clock while the plant runs."""


def _reception_stall(diag) -> str:
    """Realtime: why this test process cannot judge the run (empty if it can): it stopped receiving from
    the graph. (When it also took the 2,000 ground-truth samples a second live, beside the plant and the
    controller at SCHED_FIFO on two cores, it stopped receiving anything at all in 4 of 7 runs alone and
    2 of 3 fresh-clone runs; the truth now comes from the recorder's bag: README, Known limitations.)"""
    if not diag:
        return ""
    age = (time.time_ns() - _stamp(diag[-1])) * 1e-9
    if age <= STALL_S:
        return ""
    return (f"this test process stopped receiving from the graph (its newest /diagnostics is {age:.0f} s "
            "old while the plant runs): not judged (safety asserted on the bag)")


def _plant_periods(diag) -> int:
    """Periods the plant has run, from its newest /diagnostics status (0 before the first)."""
    st = rosgraph.diagnostic_statuses(diag, PLANT_STATUS)
    return int(st[-1][2]["periods"]) if st else 0


class _Truth:
    """Ground truth of the run: position per axis against the plant's stamps (ns), from a recorder's bag
    read after the nodes have stopped (realtime) or from the messages this process took live (lockstep)."""

    def __init__(self, series: dict[str, tuple[np.ndarray, list]]):
        self.t, self.y = {}, {}
        for a, (st, msgs) in series.items():
            order = np.argsort(st, kind="stable")
            self.t[a] = np.asarray(st)[order]
            self.y[a] = np.array([cv.named_vector_values(msgs[i])["position"] for i in order])

    @classmethod
    def from_bag(cls, bag: Path, axes) -> _Truth:
        from faultkit import raw_series

        return cls({a: (st, msgs) for a in axes for st, _, msgs in [raw_series(bag, topics.ground_truth(a))]})

    @classmethod
    def from_messages(cls, msgs: dict[str, list]) -> _Truth:
        return cls({a: (np.array([_stamp(m) for m in ms], dtype=np.int64), ms) for a, ms in msgs.items()})

    def at(self, a: str, ns: int) -> float:
        """The true position of the first sample stamped at or after ``ns``."""
        i = int(np.searchsorted(self.t[a], ns))
        assert i < self.t[a].size, (a, ns, int(self.t[a][-1]))
        return float(self.y[a][i])

    def since(self, a: str, ns0: int) -> np.ndarray:
        """The true positions of the samples stamped at or after ``ns0``."""
        return self.y[a][self.t[a] >= ns0]


def _goal(positions: dict[str, float]):
    joints = list(positions)
    return cv.trajectory_msg(0, joints, [(0, tuple(positions[j] for j in joints), None, None)])


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_bolt_pattern_holes_as_goals_one_at_a_time(start_node, graph, mode, tmp_path):
    sc = load_scenario("bolt_pattern")
    sp = sc.sensor_params()
    axes = ("slew", "pitch")
    status = {a: graph.collect(topics.trajectory_status(a), MESSAGE_TYPES["trajectory_status"], qos.STATUS)
              for a in axes}
    diag = graph.collect(topics.DIAGNOSTICS, MESSAGE_TYPES["diagnostics"], qos.DIAGNOSTICS)
    # The ground truth (2,000 messages a second): realtime from a recorder's bag after the run, because this
    # Python process, taking it live beside the SCHED_FIFO nodes, stopped receiving anything in 4 of 7 runs
    # (README, Known limitations); lockstep live (no stall seen there; with a recorder the lockstep case
    # took 74 s of a fresh-clone run's two-worker phase, against 45-48 s live before)
    live_truth = ({a: graph.collect(topics.ground_truth(a), MESSAGE_TYPES["ground_truth"], qos.LOOP)
                   for a in axes} if mode == "lockstep" else None)
    rec = (None if live_truth is not None else
           start_node("drillarm_bringup", "recorder_node",
                      {"out_dir": str(tmp_path), "name": "bag", "axes": list(axes), "mode": mode}))
    ctrl = start_node("drillarm_control", "controller_node", {"controller": "pltv_mpc", "clock_mode": mode})
    nodes = [p for p in (ctrl, rec) if p is not None]
    assert graph.wait_for_publishers([topics.valve_current(a) for a in axes], 1, 180,
                                     alive=nodes), ctrl.output()
    plant = start_node("drillarm_plant", "plant_node",
                       {"scenario": "bolt_pattern", "clock_mode": mode, "duration_s": 200.0,
                        "play_reference": False, "wait_for_subscribers": len(nodes),
                        "wait_for_truth_subscribers": 1, "lockstep_timeout_s": 30.0})
    nodes = [plant, *nodes]   # (stopped in this order: the recorder gets every sample the plant sent)
    # running, holding its position: the status is published on change, the plant's diagnostics periodically
    assert graph.spin_until(lambda: all(status[a] for a in axes) and _plant_periods(diag) >= 200, 300,
                            alive=nodes), plant.output()

    def not_judged() -> str:
        """Realtime: why a goal cannot be judged here ('' if it can): the machine did not run the loop, or
        this process stopped receiving from a plant that runs on."""
        return (_shortfall(diag, axes, ctrl.output())
                or (_reception_stall(diag) if plant.running() else ""))

    def read_truth(until_ns: int | None = None) -> _Truth:
        """The ground truth so far (lockstep: once it has come up to ``until_ns``), or after the stop."""
        if live_truth is not None:
            if until_ns is not None:
                def there() -> bool:
                    return all(ms and _stamp(ms[-1]) >= until_ns for ms in live_truth.values())
                assert graph.spin_until(there, 120, alive=nodes), \
                    {a: _stamp(ms[-1]) for a, ms in live_truth.items()}
            return _Truth.from_messages(live_truth)
        for p in nodes:
            p.stop()
        assert rec.returncode == 0, rec.output()
        return _Truth.from_bag(tmp_path / "bag", axes)

    tol = {a: default_motion(a).position_tolerance for a in axes}   # (not set: the default)
    # the sensor's own error on top of the tolerance: resolution (one count) plus 5 sigma of noise
    sensor_err = {"slew": 2 * math.pi / 2 ** sp.encoder_bits + 5 * sp.encoder_noise_rad,
                  "pitch": sp.displacement_resolution_m + 5 * sp.displacement_noise_m}
    reached = []   # (goal index, hole, sample stamp judged in position per axis, time to it)
    first = readme_message()   # the README's one-message example first, then the holes
    goals = [dict(zip(first.joint_names, first.points[0].positions, strict=True)), *_holes()]
    prev_goal = {a: sc.axes[a].initial for a in axes}   # the plant starts there and the controller holds
    for i, hole in enumerate(goals):
        n_status = {a: len(status[a]) for a in axes}
        graph.send_trajectory(first if i == 0 else _goal(hole), alive=[ctrl, plant],
                              acknowledged=_taken_by(status))

        def arrived(i=i, n_status=n_status):
            for a in axes:
                new = _status(status[a][n_status[a]:])
                if not any(int(v["accepted"]) == i + 1 and v["in_position"] == "True" for _, _, v in new):
                    return False
            return True
        # realtime: the move takes its planned time on the wall clock; three times that plus 15 s for the
        # settling and the messages, then the run is judged (a machine that cannot run the loop is skipped)
        t_move = max(1.875 * abs(hole[a] - prev_goal[a]) / default_motion(a).max_velocity for a in axes)
        # (realtime, a machine that does not run the loop: once the planned move and 5 s of settling are
        # over, a shortfall ends the wait; the goal is not judged then, only the safety below)
        t_wait0, checked = time.monotonic(), [0.0]

        def arrived_or_short(i=i, n_status=n_status, t_move=t_move, t_wait0=t_wait0, checked=checked):
            if arrived(i, n_status):
                return True
            now = time.monotonic()
            if mode != "realtime" or now - t_wait0 < t_move + 5.0 or now - checked[0] < 1.0:
                return False
            checked[0] = now
            return bool(not_judged())

        wait_s = 300 if mode == "lockstep" else 3 * t_move + 15
        graph.spin_until(arrived_or_short, wait_s, alive=[ctrl, plant])
        # the move starts at the sample the controller accepted it (its status is published on that change)
        t_sent = min((ns for a in axes for ns, _, v in _status(status[a][n_status[a]:])
                      if int(v["accepted"]) == i + 1), default=None)
        assert t_sent is not None, (i, {a: _status(status[a][-2:]) for a in axes})
        if not arrived(i, n_status):
            short = not_judged() if mode == "realtime" else ""
            last = {a: _status(status[a][-3:]) for a in axes}
            truth = read_truth()
            for a in axes:   # safety whatever the machine: no runaway off the path to the hole, any sample
                y = truth.since(a, t_sent)
                lo, hi = min(prev_goal[a], hole[a]), max(prev_goal[a], hole[a])
                assert y.size and lo - RUNAWAY_BOUND[a] <= y.min() and y.max() <= hi + RUNAWAY_BOUND[a], \
                    (a, y.min(initial=np.nan), y.max(initial=np.nan), prev_goal[a], hole[a])
            if short:
                pytest.skip(f"goal {i} not reported in position: {short}")
            raise AssertionError((i, hole, last, ctrl.output()[-3000:]))
        t_in_ax = {a: next(ns for ns, _, v in _status(status[a][n_status[a]:])
                           if int(v["accepted"]) == i + 1 and v["in_position"] == "True") for a in axes}
        reached.append((i, hole, t_in_ax, (max(t_in_ax.values()) - t_sent) / S))
        for a in axes:
            assert not any("refused" in v["last_refusal"] for _, _, v in _status(status[a])
                           if v["last_refusal"])
        prev_goal = hole
    last = rosgraph.diagnostic_statuses(diag, "controller_node/slew")[-1][2]
    assert last["trajectory.accepted"] == str(len(reached))
    truth = read_truth(max(ns for _, _, t_in_ax, _ in reached for ns in t_in_ax.values()))
    figures = []
    for i, hole, t_in_ax, time_s in reached:
        row = {"hole": i, "time_s": time_s}
        for a in axes:
            # the true position of the sample the controller judged in position (the status carries its
            # stamp), within the tolerance plus what the sensor adds
            y = truth.at(a, t_in_ax[a])
            row[f"{a}_error"] = y - hole[a]
            assert abs(y - hole[a]) <= tol[a] + sensor_err[a], (i, a, y, hole[a])
        figures.append(row)
    print(f"\n{mode}: time to each goal (README example = 0, then holes 1-5; accepted -> in position, plant "
          "time) and the true error then:")
    for r in figures:
        print(f"  goal {r['hole']}: {r['time_s']:.3f} s, slew {r['slew_error']:+.2e} rad, "
              f"pitch {r['pitch_error']:+.2e} m")
    # every move within the speed limit the goals were planned for: each hole is at least the
    # quintic's minimum time away (1.875 d / v_max)
    v_max = {a: default_motion(a).max_velocity for a in axes}
    prev = {"slew": sc.axes["slew"].initial, "pitch": sc.axes["pitch"].initial}
    for r, hole in zip(figures, goals, strict=True):
        t_min = max(1.875 * abs(hole[a] - prev[a]) / v_max[a] for a in axes)
        assert r["time_s"] >= t_min * (1 - 1e-6), (r, t_min)
        prev = hole


def _traj(joints, points, stamp_ns=0):
    return cv.trajectory_msg(stamp_ns, joints, points)


def test_refusals_replacement_and_disable_through_the_node(start_node, graph, tmp_path):
    """paper_slew in lockstep. Bad trajectories during the first hold are refused with their reasons
    and change nothing (commands bit for bit those of the offline loop); a good one replaces the move
    in its middle (continuous reference, du within the limit); motion disabled mid-move stops the
    reference within the limits and a trajectory sent then is refused."""
    a = "slew"
    sc = load_scenario("paper_slew")
    lim = default_motion(a)
    status = graph.collect(topics.trajectory_status(a), MESSAGE_TYPES["trajectory_status"], qos.STATUS)
    diag = graph.collect(topics.DIAGNOSTICS, MESSAGE_TYPES["diagnostics"], qos.DIAGNOSTICS)
    # The commands and references (1 kHz each) are judged from a recorder's bag after the run, wired as
    # the launcher wires it (the controller's outputs matched by the recorder before it takes samples; the
    # plant waits for both): this process takes only the status and /diagnostics (10 Hz of plant time)
    # live. Taking three 1 kHz topics live, it fell so far behind on a loaded machine (stress-ng --cpu 1)
    # that it processed the enable service's answer after its 30 s wait, though the controller had
    # disabled motion at once.
    rec = start_node("drillarm_bringup", "recorder_node",
                     {"out_dir": str(tmp_path), "name": "bag", "axes": [a], "mode": "lockstep"})
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params("paper_slew"), "controller": "pltv_mpc",
                       "wait_for_subscribers": 1,
                       "trajectory.max_age_s": 0.5})   # the machine's default, not a scenario replay's
    assert graph.wait_for_publishers([topics.valve_current(a)], 1, 180, alive=[ctrl, rec]), ctrl.output()
    # The plant runs until the disabled stop has been judged, then it is stopped (below): the operator's
    # actions go over DDS and a service on the wall clock while lockstep runs on, so the sample at which
    # each one takes effect is read from the run, not assumed (a loaded machine answered the disable
    # 1.5 s of simulated time late, after a 7 s run had ended: fresh-clone run of 2e91739).
    plant = start_node("drillarm_plant", "plant_node",
                       {"scenario": "paper_slew", "duration_s": 40.0, "exit_at_end": True,
                        "wait_for_subscribers": 2, "lockstep_timeout_s": 30.0})
    now_ns = lambda: _plant_periods(diag) * PERIOD_NS  # noqa: E731   (the plant's time, to 0.1 s)

    def at(t_s: float) -> None:
        assert graph.spin_until(lambda: now_ns() >= t_s * S, 300, alive=[ctrl, plant, rec]), plant.output()

    y0 = sc.axes[a].initial
    bad = [  # (message, reason in the refusal)
        (_traj(["slew"], [(S, (math.nan,), None, None)]), "non-finite"),
        (_traj(["roll"], [(S, (0.3,), None, None)]), "unknown joint"),
        (_traj(["slew", "slew"], [(S, (0.3, 0.3), None, None)]), "duplicate joint"),
        (_traj(["slew"], [(S, (0.3,), None, None), (S // 2, (0.31,), None, None)]), "does not increase"),
        (_traj(["slew"], [(2 * S, (2.5,), None, None)]), "outside the axis limits"),
        (_traj(["slew"], [(S, (y0 + 1.0,), None, None)]), "speed"),
        (_traj(["slew"], [(S // 2, (y0 + 0.02,), (0.0,), None), (S, (y0,), (0.0,), None)]), "acceleration"),
        (_traj(["slew"], [(S, (y0 + 0.01,), None, None)], stamp_ns=PERIOD_NS), "in the past"),
        (_traj(["slew"], [(S, (y0, 0.1), None, None)]), "positions for 1 joint"),
    ]
    at(0.3)
    for msg, _ in bad:
        graph.send_trajectory(msg, alive=[ctrl, plant], acknowledged=_taken_by({a: status}))
        at(now_ns() * 1e-9 + 0.05)
    t_replace = 4.0
    at(t_replace)
    # replace the move (to 1.0 rad by 12 s) with one to 0.6 rad in 8 s from its arrival on (so it still
    # moves when the disable below comes, however late a loaded machine delivers it: checked below)
    graph.send_trajectory(_traj(["slew"], [(8 * S, (0.6,), (0.0,), (0.0,))]), alive=[ctrl, plant],
                          acknowledged=_taken_by({a: status}))
    at(5.5)
    from std_srvs.srv import SetBool

    res = graph.call(SetBool, "/controller_node/enable", SetBool.Request(data=False))
    assert res.success, res.message
    # the sample the controller disabled motion at: its status says so, stamped with that sample's time
    disabled = lambda: [ns for ns, _, v in _status(status) if v["motion_enabled"] == "False"]  # noqa: E731
    assert graph.spin_until(lambda: bool(disabled()), 60, alive=[ctrl, plant]), "no disabled status"
    t_dis = disabled()[0] / S
    # a stop from any speed within the limits takes at most v_max / a_max (0.5 s on slew); then 0.3 s at rest
    t_stop = lim.max_velocity / lim.max_acceleration
    at(t_dis + 0.3)
    graph.send_trajectory(_goal({"slew": 0.9}), alive=[ctrl, plant], acknowledged=_taken_by({a: status}))
    at(max(t_dis + t_stop + 0.3, now_ns() / S + 0.3))
    assert plant.interrupt() == 0, plant.output()   # as Ctrl-C ends it
    graph.spin_for(0.5)
    ctrl.stop()
    rec.stop()   # (after the controller: the bag has every command it sent)
    assert rec.returncode == 0, rec.output()
    from faultkit import raw_series

    st_cmd, _, cmd = raw_series(tmp_path / "bag", topics.valve_current(a))
    st_ref, _, refs = raw_series(tmp_path / "bag", topics.reference(a))

    reasons = [v["last_refusal"] for _, _, v in _status(status)]
    for _, why in bad:
        assert any(why in r for r in reasons), (why, sorted(set(reasons)))
        assert why in ctrl.output()
    assert any("motion is disabled" in r for r in reasons), sorted(set(reasons))

    n = min(len(cmd), len(refs))
    assert n >= int((t_dis + t_stop + 0.3) * 1e3), (n, t_dis)
    stamps = st_cmd[:n].tolist()
    assert stamps == [k * PERIOD_NS for k in range(n)]
    assert st_ref[:n].tolist() == stamps
    u = np.array([cv.valve_current_value(m) for m in cmd[:n]])
    r = np.array([cv.reference_values(m)[0] for m in refs[:n]])
    # nothing of the refused trajectories was applied: bit for bit the offline loop up to the replacement
    k_dis = int(round(t_dis * 1e3))
    off = simulate("paper_slew", "pltv_mpc", duration_s=t_dis).axes[a]
    k_rep = int(t_replace * 1e3)
    assert np.array_equal(u[:k_rep], off.u[:k_rep])
    # the replacement took effect before the disable (the move it replaced goes on to 1.0 rad by 12 s)
    assert not np.array_equal(r[:k_dis], off.r[:k_dis])
    # continuous reference: never faster than the speed limit between two samples
    dr = np.abs(np.diff(r))
    assert dr.max() <= lim.max_velocity * 1e-3 * (1 + LIMIT_SLACK) + 1e-12, dr.max()
    assert np.max(np.abs(np.diff(u))) <= DU_MAX * (1 + 1e-9)
    # disabled mid-move: the reference comes to rest within the acceleration limit and stays there
    v = np.diff(r) / 1e-3
    assert abs(v[k_dis - 2]) > 0.01, (t_dis, v[k_dis - 2])   # it was moving when disabled
    acc = np.diff(v[k_dis - 5:]) / 1e-3
    # (a second difference is the acceleration somewhere in its window; + the rounding of r / Ts^2)
    assert np.max(np.abs(acc)) <= lim.max_acceleration * (1 + LIMIT_SLACK) + 1e-6, np.max(np.abs(acc))
    k_rest = int(np.ceil((t_dis + t_stop) * 1e3))
    assert abs(v[k_rest:]).max() == 0.0 and np.ptp(r[k_rest:]) == 0.0, (t_dis, abs(v[k_rest:]).max())
