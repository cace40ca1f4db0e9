"""plant_node over real DDS: a real node subprocess (ros2 run semantics) and an rclpy node in
the test process that plays the controller. No mocks.

Physics asserted: a positive valve current opens P->A (SPEC 2.1), so the slew gear angle
and the pitch stroke increase, and a negative one reverses them; lockstep is bit-for-bit
repeatable for a seed (noise and all); bad commands never reach the valve.
"""
from __future__ import annotations

import math
import threading
import time

import pytest
import rosgraph
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import qos, topics
from drillarm_msgs_py.types import MESSAGE_TYPES

pytestmark = pytest.mark.timeout(600)

PERIOD_NS = 1_000_000
U_MAX = 0.020


class Responder:
    """Plays the controller in lockstep: answers every sensor sample stamped t_k with
    ``policy(axis, k)`` stamped t_k, and records what the plant publishes."""

    def __init__(self, g: rosgraph.Graph, axes, policy):
        self.g, self.axes, self.policy = g, tuple(axes), policy
        self.sensor = {a: [] for a in self.axes}
        self.pressure = {a: [] for a in self.axes}
        self.truth = {a: [] for a in self.axes}
        self.sent = {a: [] for a in self.axes}
        self.diag = g.collect(topics.DIAGNOSTICS, MESSAGE_TYPES["diagnostics"], qos.DIAGNOSTICS)
        self.clock = g.collect(topics.CLOCK, MESSAGE_TYPES["clock"], qos.CLOCK)
        self.pub = {}
        for a in self.axes:
            self.pub[a] = g.publisher(topics.valve_current(a), MESSAGE_TYPES["valve_current"], qos.LOOP)
            g.subscribe(topics.sensor(a), MESSAGE_TYPES["sensor"], qos.LOOP,
                        lambda m, a=a: self._on_sensor(a, m))
            g.subscribe(topics.pressure(a), MESSAGE_TYPES["pressure"], qos.LOOP,
                        lambda m, a=a: self.pressure[a].append((cv.stamp_to_ns(m.header.stamp),
                                                                *cv.pressure_values(m))))
            g.subscribe(topics.ground_truth(a), MESSAGE_TYPES["ground_truth"], qos.LOOP,
                        lambda m, a=a: self.truth[a].append((cv.stamp_to_ns(m.header.stamp),
                                                             cv.named_vector_values(m))))

    def _on_sensor(self, a, m):
        ns = cv.stamp_to_ns(m.header.stamp)
        self.sensor[a].append((ns, cv.sensor_value(m)))
        u = self.policy(a, ns // PERIOD_NS)
        if u is None:
            return
        pub = self.pub[a]
        end = time.monotonic() + 5.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:  # first answer must arrive
            time.sleep(0.002)
        pub.publish(cv.valve_current_msg(a, ns, u))
        self.sent[a].append((ns, u))


def plant_params(**kw):
    base = {"scenario": "bolt_pattern", "clock_mode": "lockstep", "duration_s": 0.3, "exit_at_end": True,
            "lockstep_timeout_s": 20.0, "wait_for_subscribers": 1, "start_delay_s": 0.5}
    base.update(kw)
    return base


def run_lockstep(start_node, graph, policy, axes=("slew", "pitch"), tag="plant", **params) -> Responder:
    r = Responder(graph, axes, policy)
    p = start_node("drillarm_plant", "plant_node", plant_params(**params), tag=tag)
    n = int(round(plant_params(**params)["duration_s"] / 1e-3))
    assert graph.spin_until(lambda: not p.running(), 240), "plant did not finish"
    assert p.returncode == 0, p.output()
    # the plant exits once its readers have acknowledged every sample: wait until this process has taken
    # them (the ground truth can lag the samples it answers), then a little for any beyond the end
    graph.spin_until(lambda: all(len(r.truth[a]) >= n for a in axes), 60)
    graph.spin_for(0.2)
    for a in axes:
        assert len(r.truth[a]) == n, f"{a}: {len(r.truth[a])} ground-truth samples, expected {n}"
        assert [ns for ns, _ in r.sensor[a]] == [k * PERIOD_NS for k in range(n)]
    return r


def step_policy(a, k):
    """+5 mA for 150 periods, then -5 mA (well beyond the dead zone, below u_max)."""
    return 0.005 if k < 150 else -0.005


def test_lockstep_direction_and_bit_for_bit_repeatable(start_node, ros_domain):
    runs = {}
    for tag, seed in (("run1", 7), ("run2", 7), ("run3", 8)):
        # a fresh test node per run, so the next plant waits for *its* subscriptions
        with rosgraph.Graph(ros_domain, name=f"pytest_{tag}") as g:
            runs[tag] = run_lockstep(start_node, g, step_policy, tag=tag, seed=seed)
    r1 = runs["run1"]
    for a in r1.axes:
        pos = [v["position"] for _, v in r1.truth[a]]
        y0, y_up, y_end = pos[0], pos[150], pos[-1]
        # positive current -> positive motion (gear angle up, cylinder extends), negative reverses it
        assert y_up - y0 > 1e-4, f"{a}: +5 mA moved {y_up - y0:.3g}"
        assert y_end < y_up - 1e-4, f"{a}: -5 mA did not reverse ({y_up:.6g} -> {y_end:.6g})"
        # the sensor sees it too (bolt_pattern: quantised, noisy sensors)
        meas = [v for _, v in r1.sensor[a]]
        assert meas[150] - meas[0] > 1e-4
        applied = [v["applied_current"] for _, v in r1.truth[a]]
        assert applied[1:151] == [0.005] * 150 and applied[151:] == [-0.005] * (len(applied) - 151)
    # /clock: one tick per sample, t_k = k Ts from 0
    assert [cv.stamp_to_ns(c.clock) for c in r1.clock] == [k * PERIOD_NS for k in range(300)]
    # same seed: identical streams (noise included); another seed: other noise
    r2, r3 = runs["run2"], runs["run3"]
    for a in r1.axes:
        assert r2.sensor[a] == r1.sensor[a]
        assert r2.pressure[a] == r1.pressure[a]
        assert r2.truth[a] == r1.truth[a]
        assert r3.sensor[a] != r1.sensor[a]


def test_lockstep_rejects_nan_and_clamps(start_node, graph):
    def policy(a, k):
        if a == "slew" and k % 10 == 5:
            return math.nan
        if a == "slew" and k % 10 == 7:
            return math.inf
        if a == "pitch" and k % 25 == 3:
            return 0.05           # 2.5 u_max
        return 0.004 if a == "slew" else -0.004
    r = run_lockstep(start_node, graph, policy, duration_s=0.2)
    n = 200
    final = rosgraph.diagnostic_statuses(r.diag, "plant_node/slew")[-1][2]
    assert int(final["rejected_nonfinite"]) == sum(1 for k in range(n) if k % 10 in (5, 7))
    assert int(final["clamped"]) == 0
    final_p = rosgraph.diagnostic_statuses(r.diag, "plant_node/pitch")[-1][2]
    assert int(final_p["clamped"]) == sum(1 for k in range(n) if k % 25 == 3)
    assert int(final_p["rejected_nonfinite"]) == 0
    # ground truth at t_(k+1) carries the current applied over [t_k, t_(k+1)]
    slew_applied = [v["applied_current"] for _, v in r.truth["slew"]][1:]
    assert all(math.isfinite(u) for u in slew_applied)
    assert slew_applied == [0.004] * (n - 1)   # a bad command keeps the last valid current
    pitch_applied = [v["applied_current"] for _, v in r.truth["pitch"]][1:]
    assert pitch_applied == [U_MAX if k % 25 == 3 else -0.004 for k in range(n - 1)]
    node = rosgraph.diagnostic_statuses(r.diag, "plant_node")[-1][2]
    assert node["periods"] == str(n) and node["controller_losses"] == "0"


@pytest.mark.realtime   # after the loss the plant free-runs on the wall clock: run alone (SPEC 9.2)
def test_lockstep_controller_lost_centres_valve_free_runs_and_resumes(start_node, graph):
    # +5 mA for the first 100 samples, silent for 300 (lost), then -3 mA again (back)
    def policy(a, k):
        return 0.005 if k < 100 else None if k < 400 else -0.003
    r = Responder(graph, ("slew",), policy)
    # watchdog 2 s, not 0.05 s: in free run a command is valid for the watchdog time after the stamp of
    # the sample it answers (SPEC 9.1), and this test process answers the free-run samples as late as
    # its receive queue (45+ ms behind on a loaded machine): a real controller answers within a period
    p = start_node("drillarm_plant", "plant_node",
                   plant_params(scenario="step_slew", duration_s=0.8, lockstep_timeout_s=0.5,
                                watchdog_timeout_s=2.0))
    assert graph.spin_until(lambda: not p.running(), 240), "plant did not finish"
    assert p.returncode == 0
    graph.spin_until(lambda: len(r.truth["slew"]) >= 800, 60)   # (taken by this process: see run_lockstep)
    graph.spin_for(0.2)
    assert "controller lost" in p.output()
    # Lockstep resumes when an answer to the current sample arrives before the next free-run tick (1 ms):
    # that is the test process's wall-clock latency, so it is reported, not asserted (SPEC 9.2); a
    # resumption is asserted where a real controller answers (test_faults_restart, lockstep)
    print(f"lockstep resumed: {'lockstep resumed' in p.output()}")
    truth = r.truth["slew"]
    assert len(truth) == 800 and [ns for ns, _ in truth] == [k * PERIOD_NS for k in range(800)]
    applied = [v["applied_current"] for _, v in truth]
    assert applied[1:101] == [0.005] * 100
    assert applied[101:401] == [0.0] * 300       # valve centred after the loss, free run goes on
    # commands again: held as they come, then lockstep. How many free-run ticks pass before the first
    # one is applied is the test process's latency on the wall clock (reported, not asserted: SPEC 9.2)
    j = applied.index(-0.003)
    assert 401 <= j < 800 - 100 and set(applied[401:j]) <= {0.0} and applied[j:] == [-0.003] * (800 - j)
    print(f"first command after the outage applied {j - 401} free-run periods late")
    vel = [v["velocity"] for _, v in truth]
    assert vel[100] > 0 and abs(vel[400]) < 0.1 * vel[100]   # the arm stopped in free run
    assert vel[-1] < 0                                       # and follows the controller again
    statuses = rosgraph.diagnostic_statuses(r.diag, "plant_node")
    assert statuses[-1][2]["controller_losses"] == "1" and statuses[-1][2]["mode"] == "ended"
    assert any(lv == 2 and msg.startswith("controller lost") for lv, msg, _ in statuses)


class WallSender:
    """Publishes a slew valve command every 5 ms from its own thread, stamped from the wall clock (the
    stamp domain of a realtime plant, SPEC 9.1) minus ``age_ns``. Commands that answer the samples this
    process receives would be as late as its receive queue: on a loaded machine this process took the
    plant's 1 kHz samples seconds behind, so its answers were seconds old (and are refused, rightly)."""

    def __init__(self, graph, u: float, age_ns: int = 0):
        self.pub = graph.publisher(topics.valve_current("slew"), MESSAGE_TYPES["valve_current"], qos.LOOP)
        self.u, self.age_ns, self.on = u, age_ns, True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.wait(0.005):
            if self.on:
                self.pub.publish(cv.valve_current_msg("slew", time.time_ns() - self.age_ns, self.u))

    def close(self):
        self._stop.set()
        self._thread.join(30.0)
        assert not self._thread.is_alive(), "sender thread did not stop"


class ValveView:
    """What the plant applies to the slew valve, as this process can follow it: the newest ground-truth
    samples (a shallow queue: a slow reader skips samples instead of falling behind) and the plant's
    slew status (10 Hz)."""

    def __init__(self, graph):
        self.applied: list[float] = []
        graph.node.create_subscription(
            MESSAGE_TYPES["ground_truth"], topics.ground_truth("slew"),
            lambda m: self.applied.append(cv.named_vector_values(m)["applied_current"]), qos.LOOP)
        self.diag = graph.collect(topics.DIAGNOSTICS, MESSAGE_TYPES["diagnostics"], qos.DIAGNOSTICS)

    def status(self) -> dict[str, str]:
        st = rosgraph.diagnostic_statuses(self.diag, "plant_node/slew")
        return st[-1][2] if st else {}

    def level(self) -> int:
        st = rosgraph.diagnostic_statuses(self.diag, "plant_node/slew")
        return st[-1][0] if st else -1

    def counter(self, key: str) -> int:
        return int(self.status().get(key, 0))


def _realtime_plant(start_node):
    # timeout 0.5 s, not the 0.05 s default: the commands come from this test process, which a loaded
    # machine can stall for longer than 50 ms (the sensor subscription only lets the plant start)
    return start_node("drillarm_plant", "plant_node",
                      {"scenario": "step_slew", "clock_mode": "realtime", "watchdog_timeout_s": 0.5,
                       "start_delay_s": 0.2, "duration_s": 3600.0})  # outlasts the test


@pytest.mark.realtime   # wall-clock plant (SPEC 9.2): what is asserted holds on any scheduler
def test_realtime_watchdog_centres_valve(start_node, graph):
    view = ValveView(graph)
    graph.node.create_subscription(MESSAGE_TYPES["sensor"], topics.sensor("slew"), lambda m: None, qos.LOOP)
    sender = WallSender(graph, 0.003)
    try:
        p = _realtime_plant(start_node)
        assert graph.spin_until(lambda: view.applied.count(0.003) > 50, 120, alive=[p]), "never applied"
        sender.on = False
        trips = view.counter("watchdog_trips")
        # without commands the valve is centred and stays centred
        assert graph.spin_until(lambda: view.counter("watchdog_trips") > trips, 60, alive=[p]), view.status()
        assert "watchdog centres the valve" in p.output()
        n = len(view.applied)  # (3x the reader's queue depth: later samples were published after the trip)
        assert graph.spin_until(lambda: len(view.applied) > n + 3 * qos.LOOP_DEPTH, 60, alive=[p])
        assert graph.spin_until(lambda: view.status().get("watchdog_active") == "True"
                                and float(view.status()["applied_current_A"]) == 0.0, 30, alive=[p]), \
            view.status()
        assert set(view.applied[-50:]) == {0.0}, view.applied[-50:]
        # commands again: the watchdog releases and the current is applied again
        sender.on = True
        n = len(view.applied)
        assert graph.spin_until(lambda: 0.003 in view.applied[n:], 60, alive=[p]), "never applied again"
    finally:
        sender.close()


@pytest.mark.realtime   # wall-clock plant (SPEC 9.2): what is asserted holds on any scheduler
def test_realtime_refuses_commands_stamped_older_than_the_watchdog_timeout(start_node, graph):
    """A command is valid for watchdog_timeout_s after its stamp (SPEC 9.1): commands stamped 2 s in
    the past never reach the valve, however they are delivered; the same commands stamped now do."""
    view = ValveView(graph)
    graph.node.create_subscription(MESSAGE_TYPES["sensor"], topics.sensor("slew"), lambda m: None, qos.LOOP)
    sender = WallSender(graph, 0.003, age_ns=2_000_000_000)  # 4x the 0.5 s timeout
    try:
        p = _realtime_plant(start_node)
        assert graph.spin_until(lambda: view.counter("stale_commands") >= 300, 120, alive=[p]), p.output()
        assert len(view.applied) > 0 and set(view.applied) == {0.0}, "a stale command reached the valve"
        st = view.status()
        assert view.level() == 1 and int(st["stale_commands"]) >= 300 and int(st["late_commands"]) == 0, st
        assert float(st["applied_current_A"]) == 0.0, st
        assert "refused (valid 0.5 s after its stamp" in p.output()
        sender.age_ns = 0
        n = len(view.applied)
        assert graph.spin_until(lambda: 0.003 in view.applied[n:], 60, alive=[p]), "fresh ones never applied"
    finally:
        sender.close()


@pytest.mark.parametrize("params, reason", [
    ({"scenario": "no_such_scenario"}, r"unknown scenario 'no_such_scenario'"),
    ({"clock_mode": "fast"}, r"clock_mode must be one of"),
    ({"period_s": -0.001}, r"period_s must be in \[1e-05, 1\] s, got -0.001"),
    ({"plant.u_dz": 0.5}, r"u_dz must be < u_max"),
    ({"sensors.dropout_probability": 2.0}, r"dropout_probability must be in \[0, 1\], got 2"),
    ({"watchdog_timeout_s": 0.0}, r"watchdog_timeout_s must be in \[0.0001, 3600\] s, got 0"),
])
def test_invalid_parameters_refused_at_start(start_node, params, reason):
    p = start_node("drillarm_plant", "plant_node", params)
    assert p.wait(120) == 2, p.output()
    assert p.wait_for_output(r"invalid parameters, not starting: .*" + reason, 5), p.output()


def test_invalid_parameter_refused_at_runtime(start_node, graph):
    # never starts (waits for 5 subscribers): only the parameter interface is exercised
    p = start_node("drillarm_plant", "plant_node", {"scenario": "step_slew", "wait_for_subscribers": 5})
    assert p.wait_for_output(r"waiting for 5 subscriber", 120), p.output()
    res = graph.set_parameters("/plant_node", {"watchdog_timeout_s": -1.0})
    assert not res[0].successful and "watchdog_timeout_s" in res[0].reason
    res = graph.set_parameters("/plant_node", {"lockstep_timeout_s": math.nan})
    assert not res[0].successful
    res = graph.set_parameters("/plant_node", {"scenario": "paper_pitch"})
    assert not res[0].successful and "read-only" in res[0].reason
    assert graph.get_parameters("/plant_node", ["watchdog_timeout_s", "lockstep_timeout_s", "scenario"]) == \
        {"watchdog_timeout_s": 0.05, "lockstep_timeout_s": 1.0, "scenario": "step_slew"}
    res = graph.set_parameters("/plant_node", {"watchdog_timeout_s": 0.2})
    assert res[0].successful
    assert graph.get_parameters("/plant_node", ["watchdog_timeout_s"])["watchdog_timeout_s"] == 0.2
    assert p.running()


def test_parameter_file_with_nested_sections(start_node, graph, tmp_path):
    path = tmp_path / "plant.yaml"
    path.write_text("plant_node:\n  ros__parameters:\n    scenario: bolt_pattern\n"
                    "    wait_for_subscribers: 5\n"
                    "    sensors:\n      encoder_bits: 16\n      dropout_mode: invalid\n"
                    "    plant:\n      friction_scale: 2.0\n      p_s: 8.0e+6\n")
    p = start_node("drillarm_plant", "plant_node", params_files=[path])
    assert p.wait_for_output(r"waiting for 5 subscriber", 120), p.output()
    got = graph.get_parameters("/plant_node", ["sensors.encoder_bits", "sensors.dropout_mode",
                                               "sensors.pressure_noise_pa", "plant.friction_scale",
                                               "plant.J_t_scale", "plant.p_s"])
    # given values win; the others keep the scenario's settings (bolt_pattern: noise, J_t +20 %)
    assert got == {"sensors.encoder_bits": 16, "sensors.dropout_mode": "invalid",
                   "sensors.pressure_noise_pa": 2.0e4, "plant.friction_scale": 2.0, "plant.J_t_scale": 1.2,
                   "plant.p_s": 8.0e6}
