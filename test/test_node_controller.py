"""controller_node over real DDS (real node subprocesses, an rclpy node in the test process).

- plant_node + controller_node in lockstep reproduce drillarm_sim.simulate bit for bit
  (per-step valve currents, true and measured positions, metrics);
- NaN or stale input: 0 A and an ERROR diagnostic at once, then a bumpless restart;
- invalid parameters are refused with the reason (start: exit 2; run time: set refused);
- a parameter file in the configs/tuner layout loads as is.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rosgraph
from drillarm_bringup.launcher import scenario_controller_params
from drillarm_bringup.metrics import compute_metrics
from drillarm_control.configs import CONFIG_DIR, load_config
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import qos, topics
from drillarm_msgs_py.types import MESSAGE_TYPES
from drillarm_plant.scenario_player import trajectory_messages
from drillarm_sim.simulate import simulate

pytestmark = pytest.mark.timeout(900)

PERIOD_NS = 1_000_000
ERROR = 2
OK = 0


def _collect(graph, kind, axes):
    return {a: graph.collect(getattr(topics, kind)(a), MESSAGE_TYPES[kind], qos.LOOP) for a in axes}


@pytest.mark.parametrize("scenario, duration_s, axes", [
    ("step_slew", 2.0, ("slew",)),
    ("step_pitch", 2.0, ("pitch",)),
    ("bolt_pattern", 1.5, ("slew", "pitch")),  # both axes, noisy sensors, off-nominal plant, load step at 1 s
])
def test_lockstep_over_dds_reproduces_simulate_exactly(start_node, graph, scenario, duration_s, axes):
    n = int(round(duration_s / 1e-3))
    truth = _collect(graph, "ground_truth", axes)
    cmd = _collect(graph, "valve_current", axes)
    sens = _collect(graph, "sensor", axes)
    ref = _collect(graph, "reference", axes)
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params(scenario), "controller": "pltv_mpc"})
    assert graph.wait_for_publishers([topics.valve_current(a) for a in axes], 1, 180, alive=[ctrl]), \
        ctrl.output()
    plant = start_node("drillarm_plant", "plant_node",
                       {"scenario": scenario, "duration_s": duration_s, "exit_at_end": True,
                        "wait_for_subscribers": 2, "lockstep_timeout_s": 30.0})
    # every stream compared below, complete: this process takes them from its reader queues in its own
    # order, so one topic can lag the others when the plant ends (fresh-clone run: 1717 of 2000
    # sensor samples taken when truth and commands were complete)
    streams = (truth, cmd, sens, ref)
    done = lambda: all(len(s[a]) >= n for s in streams for a in axes)  # noqa: E731
    assert graph.spin_until(lambda: done() and not plant.running(), 300, alive=[ctrl]), \
        (plant.output(), {a: [len(s[a]) for s in streams] for a in axes})
    assert plant.returncode == 0
    assert "controller losses 0" in plant.output()

    res = simulate(scenario, "pltv_mpc", duration_s=duration_s)
    moved = []
    for a in axes:
        tr = res.axes[a]
        assert tr.t.size == n
        stamps = [cv.stamp_to_ns(m.header.stamp) for m in cmd[a]]
        assert stamps[:n] == [k * PERIOD_NS for k in range(n)], "one command per sample, stamped t_k"
        u = np.array([cv.valve_current_value(m) for m in cmd[a][:n]])
        y = np.array([cv.named_vector_values(m)["position"] for m in truth[a][:n]])
        y_meas = np.array([cv.sensor_value(m) for m in sens[a][:n]])
        r = np.array([cv.reference_values(m)[0] for m in ref[a][:n]])
        assert np.array_equal(u, tr.u), f"{a}: max |du| {np.max(np.abs(u - tr.u)):.3g} A"
        assert np.array_equal(y, tr.y), f"{a}: max |dy| {np.max(np.abs(y - tr.y)):.3g}"
        assert np.array_equal(y_meas, tr.y_meas)
        assert np.array_equal(r, tr.r)
        # an active loop (not a trivially equal idle run)
        assert np.ptp(u) > 1e-4
        moved.append(np.ptp(y) > 0)
        t = np.array(stamps[:n]) * 1e-9   # = simulate's (k period_ns) 1e-9
        m_dds = compute_metrics(t, r, y, u)
        m_off = compute_metrics(tr.t, tr.r, tr.y, tr.u)
        assert m_dds == m_off
    assert any(moved)


class FakePlant:
    """Plays the plant in lockstep for one axis: publishes sensor/pressure stamped t_k,
    advances k when the command for t_k arrives. ``sample(k)`` -> (y, p1, p2) or None for
    'send only the pressure' (a missing sensor sample)."""

    def __init__(self, graph, axis, sample):
        self.g, self.axis, self.sample = graph, axis, sample
        self.pub_s = graph.publisher(topics.sensor(axis), MESSAGE_TYPES["sensor"], qos.LOOP)
        self.pub_p = graph.publisher(topics.pressure(axis), MESSAGE_TYPES["pressure"], qos.LOOP)
        self.answers: dict[int, float] = {}
        graph.subscribe(topics.valve_current(axis), MESSAGE_TYPES["valve_current"], qos.LOOP, self._on_cmd)
        self.diag = graph.collect(topics.DIAGNOSTICS, MESSAGE_TYPES["diagnostics"], qos.DIAGNOSTICS)
        self.k = 0

    def _on_cmd(self, m):
        self.answers[cv.stamp_to_ns(m.header.stamp) // PERIOD_NS] = cv.valve_current_value(m)

    def publish(self, k):
        s = self.sample(k)
        ns = k * PERIOD_NS
        if s is not None:
            self.pub_s.publish(cv.sensor_msg(self.axis, ns, s[0]))
            self.pub_p.publish(cv.pressure_msg(ns, s[1], s[2]))
        else:
            self.pub_p.publish(cv.pressure_msg(ns, 3.5e6, 3.5e6))

    def run(self, n, timeout_s=120.0):
        for k in range(n):
            self.publish(k)
            assert self.g.spin_until(lambda k=k: k in self.answers, timeout_s), f"no answer for k={k}"


def test_lockstep_nan_and_stale_input_give_zero_and_error_then_resume(start_node, graph):
    y_meas = 0.19   # 10 mrad below the step_slew reference (0.2 rad until 0.2 s): the controller pushes up

    def sample(k):
        if 50 <= k < 60:
            return (math.nan, 3.5e6, 3.5e6)
        if k == 100:
            return None          # pressure only: the sample set of t_100 stays incomplete
        return (y_meas, 3.5e6, 3.5e6)
    fp = FakePlant(graph, "slew", sample)
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params("step_slew"), "controller": "pltv_mpc",
                       "stale_timeout_s": 0.3})
    graph.send_trajectory(trajectory_messages("step_slew"), alive=[ctrl])
    assert graph.wait_for_matched([fp.pub_s, fp.pub_p], 1, 180, alive=[ctrl]), ctrl.output()
    assert graph.wait_for_publishers([topics.valve_current("slew")], 1, 60, alive=[ctrl])
    fp.run(150)
    u = [fp.answers[k] for k in range(150)]
    assert all(x > 0 for x in u[5:50]), u[:50]
    assert u[50:60] == [0.0] * 10                      # NaN never reaches the valve
    assert all(x > 0 for x in u[61:100])               # resumed after re-initialisation
    assert u[100] == 0.0                               # incomplete sample set: answered 0 A after the timeout
    assert all(x > 0 for x in u[102:150])
    # the controller's diagnostics come once a second (wall) in lockstep: the second one from now was
    # made after the last answer, whatever a loaded machine delays
    n_diag = len(rosgraph.diagnostic_statuses(fp.diag, "controller_node/slew"))
    assert graph.spin_until(lambda: len(rosgraph.diagnostic_statuses(fp.diag, "controller_node/slew"))
                            >= n_diag + 2, 60, alive=[ctrl]), ctrl.output()
    st = rosgraph.diagnostic_statuses(fp.diag, "controller_node/slew")
    errors = [msg for lv, msg, _ in st if lv == ERROR]
    assert any("non-finite measurement" in msg for msg in errors), errors
    assert any("stale sensor" in msg for msg in errors), errors
    lv, _, vals = st[-1]
    assert lv == OK
    assert vals["rejected_inputs"] == "10" and vals["stale_events"] == "1" and vals["resets"] == "3"
    assert "controller re-initialised" in ctrl.output()


def test_realtime_stale_sensor_gives_zero_then_resumes(start_node, graph):
    pub_s = graph.publisher(topics.sensor("slew"), MESSAGE_TYPES["sensor"], qos.LOOP)
    pub_p = graph.publisher(topics.pressure("slew"), MESSAGE_TYPES["pressure"], qos.LOOP)
    cmds = graph.collect(topics.valve_current("slew"), MESSAGE_TYPES["valve_current"], qos.LOOP)
    diag = graph.collect(topics.DIAGNOSTICS, MESSAGE_TYPES["diagnostics"], qos.DIAGNOSTICS)
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params("step_slew"), "controller": "pltv_mpc",
                       "clock_mode": "realtime",
                       "rate_hz": 200.0, "stale_timeout_s": 0.3})
    graph.send_trajectory(trajectory_messages("step_slew"), alive=[ctrl])
    assert graph.wait_for_matched([pub_s, pub_p], 1, 180, alive=[ctrl]), ctrl.output()
    send = {"sensor": True}

    def tick():
        ns = graph.node.get_clock().now().nanoseconds
        if send["sensor"]:
            pub_s.publish(cv.sensor_msg("slew", ns, 0.19))
        pub_p.publish(cv.pressure_msg(ns, 3.5e6, 3.5e6))
    graph.node.create_timer(0.01, tick)
    values = lambda i0=0: [cv.valve_current_value(m) for m in cmds[i0:]]  # noqa: E731
    assert graph.spin_until(lambda: sum(1 for x in values() if x > 0) > 50, 120, alive=[ctrl])
    send["sensor"] = False
    i_stop = len(cmds)
    # 0 A for as long as the sensor is stale (100 commands at 200 Hz = 0.5 s)
    assert graph.spin_until(lambda: len(values(i_stop)) > 100 and set(values(i_stop)[-100:]) == {0.0}, 60,
                            alive=[ctrl]), values(i_stop)
    assert any(lv == ERROR and "stale sensor" in msg
               for lv, msg, _ in rosgraph.diagnostic_statuses(diag, "controller_node/slew"))
    send["sensor"] = True
    i_back = len(cmds)
    assert graph.spin_until(lambda: sum(1 for x in values(i_back) if x > 0) > 20, 60, alive=[ctrl])
    last_level = lambda: rosgraph.diagnostic_statuses(diag, "controller_node/slew")[-1][0]  # noqa: E731
    assert graph.spin_until(lambda: last_level() == OK, 30)
    assert "control resumed" in ctrl.output()


def test_start_up_holds_the_measured_position_until_a_trajectory_comes(start_node, graph):
    """Started without a scenario (as on a machine): the reference is the first measured position."""
    fp = FakePlant(graph, "slew", lambda k: (1.234, 3.5e6, 3.5e6))
    refs = graph.collect(topics.reference("slew"), MESSAGE_TYPES["reference"], qos.LOOP)
    ctrl = start_node("drillarm_control", "controller_node", {"axes": ["slew"]})
    assert graph.wait_for_matched([fp.pub_s, fp.pub_p], 1, 180, alive=[ctrl]), ctrl.output()
    assert graph.wait_for_publishers([topics.valve_current("slew")], 1, 60, alive=[ctrl])
    fp.run(40)
    assert graph.spin_until(lambda: len(refs) >= 40, 30)
    assert [cv.reference_values(m) for m in refs[:40]] == [(1.234, 0.0)] * 40
    assert all(abs(fp.answers[k]) <= 0.020 for k in range(40))


def test_realtime_plant_and_controller_track_a_step(start_node, graph):
    truth = graph.collect(topics.ground_truth("slew"), MESSAGE_TYPES["ground_truth"], qos.LOOP)
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params("step_slew"), "controller": "pltv_mpc",
                       "clock_mode": "realtime",
                       "stale_timeout_s": 0.5})
    assert graph.wait_for_publishers([topics.valve_current("slew")], 1, 180, alive=[ctrl]), ctrl.output()
    plant = start_node("drillarm_plant", "plant_node",
                       {"scenario": "step_slew", "clock_mode": "realtime", "duration_s": 2.0,
                        "exit_at_end": True, "wait_for_truth_subscribers": 1})
    assert graph.spin_until(lambda: not plant.running(), 120, alive=[ctrl]), plant.output()
    assert plant.returncode == 0
    # the plant exits once its readers have acknowledged every sample (they are in this process's reader
    # queue then): wait until this process has taken them, however far behind a loaded machine left it
    assert graph.spin_until(lambda: len(truth) >= 2000, 60), len(truth)
    graph.spin_for(0.2)   # (a sample beyond the end would show here)
    y = [cv.named_vector_values(m)["position"] for m in truth]
    stamps = [cv.stamp_to_ns(m.header.stamp) for m in truth]
    assert len(y) == 2000 and all(b - a == PERIOD_NS for a, b in zip(stamps, stamps[1:], strict=False))
    # 0.2 -> 0.3 rad step at 0.2 s: reached within 10 % of the step by the end (loose: wall-clock
    # jitter on a loaded machine is real in this mode)
    assert y[0] == 0.2 and abs(y[-1] - 0.3) < 0.01, (y[0], y[-1])


@pytest.mark.parametrize("params, reason", [
    ({"slew.mpc.Nc": 50}, r"Nc must be <= Np"),
    ({"slew.mpc.Q": -1.0}, r"slew\.mpc\.Q: Q must be in \(0, 1e\+20\]"),
    ({"rate_hz": 0.0}, r"rate_hz.*out of range"),
    ({"controller": "no_such_config"}, r"unknown configuration 'no_such_config'"),
    ({"controller": "pltv_mpc", "kind": "pid"}, r"contradicts"),
    ({"axes": ["slew", "roll"]}, r"axes must list distinct axes"),
    ({"slew.motion.max_velocity": -1.0}, r"max_velocity"),
])
def test_invalid_parameters_refused_at_start(start_node, params, reason):
    p = start_node("drillarm_control", "controller_node", {"axes": ["slew"], **params})
    assert p.wait(180) == 2, p.output()
    assert p.wait_for_output(r"invalid parameters, not starting: .*" + reason, 5), p.output()


def test_invalid_parameters_refused_at_runtime(start_node, graph):
    p = start_node("drillarm_control", "controller_node", {"axes": ["slew"], "controller": "pltv_mpc"})
    assert p.wait_for_output(r"controller pltv_mpc \(eso_mpc\) on slew", 180), p.output()
    node = "/controller_node"
    for bad, why in (({"slew.mpc.Nc": 50}, "Nc must be <= Np"),
                     ({"slew.mpc.R": -5.0}, "slew.mpc.R out of range"),
                     ({"rate_hz": 0.0}, "rate_hz"), ({"slew.eso.w0": 0.0}, "w0"),
                     ({"axes": ["pitch"]}, "read-only"), ({"slew.motion.max_velocity": 0.0}, "max_velocity")):
        res = graph.set_parameters(node, bad)
        assert not res[0].successful and why in res[0].reason, (bad, res[0].reason)
    mp = load_config("pltv_mpc").axis("slew").get("mpc")  # the shipped (PSO-tuned) values, unchanged
    assert graph.get_parameters(node, ["slew.mpc.Nc", "slew.mpc.R", "rate_hz", "slew.eso.w0"]) == \
        {"slew.mpc.Nc": mp.Nc, "slew.mpc.R": mp.R, "rate_hz": 1000.0, "slew.eso.w0": 100.0}
    res = graph.set_parameters(node, {"slew.mpc.Q": 1.0e12})
    assert res[0].successful, res[0].reason
    assert graph.get_parameters(node, ["slew.mpc.Q"]) == {"slew.mpc.Q": 1.0e12}
    time.sleep(0.2)
    assert p.running()


def test_parameter_file_of_the_config_layout_loads_as_is(start_node, graph):
    # a shipped PID configuration file (same layout as the tuner's output), no controller:=
    path = CONFIG_DIR / "pid.yaml"
    cfg = load_config(path)
    p = start_node("drillarm_control", "controller_node", {"axes": ["slew"]}, params_files=[path])
    assert p.wait_for_output(r"controller pid \(pid\) on slew", 180), p.output()
    expect = {f"slew.pid.{k}": getattr(cfg.axis("slew").get("pid"), k) for k in ("Kp", "Ki", "Kd")}
    got = graph.get_parameters("/controller_node", [*expect, "kind", "controller"])
    assert got == {**expect, "kind": "pid", "controller": "pid"}
    res = graph.set_parameters("/controller_node", {"controller": "pltv_mpc"})
    assert not res[0].successful and "run time" in res[0].reason


def test_parameter_file_that_inherits_gives_only_the_differences(start_node, graph, tmp_path):
    path = tmp_path / "my_tuned.yaml"
    path.write_text("/**:\n  ros__parameters:\n    config_name: my_tuned\n    inherits: pid\n"
                    "    slew:\n      pid: {Kp: 55.0}\n")
    base = load_config("pid").axis("slew").get("pid")
    p = start_node("drillarm_control", "controller_node", {"axes": ["slew"]}, params_files=[path])
    assert p.wait_for_output(r"controller my_tuned \(pid\) on slew", 180), p.output()
    got = graph.get_parameters("/controller_node", ["slew.pid.Kp", "slew.pid.Ki", "slew.pid.Kd", "kind"])
    assert got == {"slew.pid.Kp": 55.0, "slew.pid.Ki": base.Ki, "slew.pid.Kd": base.Kd, "kind": "pid"}
