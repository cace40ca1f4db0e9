"""Bag analysis on bags with known signals: metrics against closed forms, outputs, determinism.

Synthetic bags are written with drillarm_bringup.bag.BagWriter (messages serialized by
rosbags); the analysis reads them with mcap + rosbags, and the tests cross-check the
extracted series with the other decoder (mcap_ros2). One test runs the whole chain over
DDS: a publisher node here -> a real recorder_node process -> analysis.
"""
from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from drillarm_bringup.analysis import analyze, load_run, main
from drillarm_bringup.bag import BagWriter
from drillarm_msgs_py import qos, topics, types
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

TS = 1e-3
TS_NS = 1_000_000
N = 2000
STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


def _time(ns: int):
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _js(ns: int, names, pos=(), vel=(), eff=()) -> bytes:
    msg = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=_time(ns), frame_id=""), name=list(names),
        position=np.array(pos, dtype=float), velocity=np.array(vel, dtype=float),
        effort=np.array(eff, dtype=float))
    return bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def _diag(ns: int, name: str, values: dict[str, str]) -> bytes:
    kv = [T["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in values.items()]
    st = T["diagnostic_msgs/msg/DiagnosticStatus"](level=b"\x00"[0], name=name, message="", hardware_id="x",
                                                   values=kv)
    hdr = T["std_msgs/msg/Header"](stamp=_time(ns), frame_id="")
    msg = T["diagnostic_msgs/msg/DiagnosticArray"](header=hdr, status=[st])
    return bytes(STORE.serialize_cdr(msg, "diagnostic_msgs/msg/DiagnosticArray"))


def write_bag(path: Path, signals: dict[str, dict], *, scenario: str, controller: str, mode: str,
              stamp0_ns: int = 0, drop: dict[tuple[str, str], set[int]] | None = None,
              ref_offset_ns: int = 0, diag_solve_us: list[float] | None = None, close: bool = True,
              cmd_delay_ns: int = 400_000, sensor_delay_ns: int = 100_000) -> BagWriter:
    """A bag as the graph would record it. ``signals[axis]`` has arrays r, y, u (length N),
    optional load and z4. Receive times: sample stamp + sensor_delay (plant topics) and
    + cmd_delay (controller topics)."""
    drop = drop or {}
    custom = {"scenario": scenario, "controller": controller, "mode": mode, "period_s": repr(TS)}
    w = BagWriter(path, custom_data=custom)
    w.add_metadata("drillarm", custom)
    axes = tuple(signals)
    ch = {t: w.add_topic(t, types.TYPE_NAMES[types.kind_of(t)], [qos.for_kind(types.kind_of(t))])
          for t in topics.all_topics(axes)}
    joint = topics.JOINT_NAMES
    for k in range(N):
        ns = stamp0_ns + k * TS_NS
        rx_plant, rx_ctl = ns + sensor_delay_ns, ns + cmd_delay_ns
        w.write(ch[topics.CLOCK], rx_plant, ns, bytes(STORE.serialize_cdr(
            T["rosgraph_msgs/msg/Clock"](clock=_time(ns)), "rosgraph_msgs/msg/Clock")))
        for a, s in signals.items():
            gt = {"position": s["y"][k], "velocity": 0.0, "applied_current": s["u"][k],
                  "external_load": s.get("load", np.zeros(N))[k], "p1": 3e6, "p2": 2e6}
            z = [s["y"][k], 0, 0, s.get("z4", np.zeros(N))[k]]
            msgs = {"ground_truth": (rx_plant, _js(ns, types.GROUND_TRUTH_FIELDS,
                                                   [gt[f] for f in types.GROUND_TRUTH_FIELDS])),
                    "sensor": (rx_plant, _js(ns, [joint[a]], [s["y"][k]])),
                    "pressure": (rx_plant, _js(ns, types.PRESSURE_FIELDS, [3.1e6, 2.1e6])),
                    "valve_current": (rx_ctl, _js(ns, [joint[a]], eff=[s["u"][k]])),
                    "reference": (rx_ctl, _js(ns - ref_offset_ns, [joint[a]], [s["r"][k]], [0.1])),
                    "estimate": (rx_ctl, _js(ns, types.ESTIMATE_FIELDS, z))}
            for kind, (rx, data) in msgs.items():
                if k not in drop.get((a, kind), ()):
                    w.write(ch[f"/drillarm/{a}/{kind}"], rx, ns, data)
    for i, v in enumerate(diag_solve_us or []):
        vals = {"solve_time_s": repr(v * 1e-6), "deadline_misses": str(i), "status": "solved"}
        ns = stamp0_ns + i
        w.write(ch[topics.DIAGNOSTICS], ns, ns, _diag(ns, "controller/slew", vals))
    if close:
        w.close()
    else:
        w.flush()
    return w


k = np.arange(N)
t = (k * TS_NS) * 1e-9  # the contract's float time of sample k
E0 = 1e-3           # constant slew error, rad
A_RAMP = 2e-3       # pitch error ramp, m/s
SLEW = {"r": 0.2 + 0.1 * t, "u": 0.01 * np.sin(2 * np.pi * 5 * t), "load": 2000.0 * (t > 1.0),
        "z4": 50.0 * (t > 1.0)}
SLEW["y"] = SLEW["r"] - E0
PITCH = {"r": 0.02 + 0.01 * t, "u": np.full(N, 0.005)}
PITCH["y"] = PITCH["r"] - A_RAMP * t


def expected_slew() -> dict[str, float]:
    return {"MEAE": E0, "SDAE": 0.0, "IAE": E0 * N * TS, "ITAE": E0 * TS**2 * N * (N - 1) / 2,
            "max_abs_error": E0, "final_abs_error": E0, "rms_current_A": 0.01 / np.sqrt(2),
            "peak_current_A": 0.01}


def expected_pitch() -> dict[str, float]:
    # |e_k| = a Ts k, k = 0..N-1 (left rectangle, dt = Ts)
    return {"MEAE": A_RAMP * TS * (N - 1) / 2, "IAE": A_RAMP * TS**2 * N * (N - 1) / 2,
            "ITAE": A_RAMP * TS**3 * (N - 1) * N * (2 * N - 1) / 6,
            "SDAE": A_RAMP * TS * np.sqrt((N * N - 1) / 12.0),  # population std of 0..N-1
            "max_abs_error": A_RAMP * TS * (N - 1), "final_abs_error": A_RAMP * TS * (N - 1),
            "rms_current_A": 0.005, "peak_current_A": 0.005}


def assert_metrics(got: dict, want: dict) -> None:
    assert set(got) == set(want) | {"MEAE", "SDAE", "ITAE", "IAE", "max_abs_error", "final_abs_error",
                                    "rms_current_A", "peak_current_A"}
    for key, v in want.items():
        assert got[key] == pytest.approx(v, rel=1e-9, abs=1e-15), key


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    write_bag(root / "lock", {"slew": SLEW, "pitch": PITCH}, scenario="synthetic", controller="ctlA",
              mode="lockstep", diag_solve_us=list(range(1, 101)))
    # realtime: wall-clock stamps; pitch's reference never moves -> left out
    still = dict(PITCH, r=np.full(N, 0.05), y=np.full(N, 0.05))
    write_bag(root / "rt", {"slew": SLEW, "pitch": still}, scenario="synthetic", controller="ctlB",
              mode="realtime", stamp0_ns=1_700_000_000 * 10**9)
    return root


def test_metrics_match_closed_forms(bags):
    run = load_run(bags / "lock")
    assert (run.scenario, run.controller, run.mode) == ("synthetic", "ctlA", "lockstep")
    assert run.period_s == TS and run.finished
    s = analyze([bags / "lock"], bags / "out_lock", plots=False)[0]
    assert_metrics(s["axes"]["slew"], expected_slew())
    assert_metrics(s["axes"]["pitch"], expected_pitch())
    assert s["details"]["slew"]["samples_scored"] == N
    assert s["details"]["slew"]["u_violations"] == 0 and s["details"]["slew"]["du_violations"] == 0
    # t is the scenario time, SI units throughout
    np.testing.assert_array_equal(run.axes["slew"].t, t)
    np.testing.assert_array_equal(run.axes["slew"].load, SLEW["load"])
    np.testing.assert_array_equal(run.axes["slew"].z[:, 3], SLEW["z4"])


def test_series_agree_with_the_other_decoder(bags):
    run = load_run(bags / "lock")
    by_stamp: dict[tuple[str, int], float] = {}
    with open(bags / "lock" / "lock_0.mcap", "rb") as f:
        for _s, ch, _m, dec in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if ch.topic == topics.valve_current("pitch"):
                by_stamp[("u", dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec)] = dec.effort[0]
            elif ch.topic == topics.reference("pitch"):
                by_stamp[("r", dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec)] = dec.position[0]
    ax = run.axes["pitch"]
    np.testing.assert_array_equal(ax.u, [by_stamp[("u", int(s))] for s in ax.stamp_ns])
    np.testing.assert_array_equal(ax.r, [by_stamp[("r", int(s))] for s in ax.stamp_ns])


def test_outputs_and_rerun_is_identical(bags):
    out = bags / "out_both"
    scores = analyze([bags / "lock", bags / "rt"], out)
    data = json.loads((out / "scores.json").read_text())
    assert isinstance(data, list) and len(data) == 2
    first = data[0]
    assert {"scenario", "controller", "mode", "axes"} <= set(first)
    assert set(first["axes"]) == {"slew", "pitch"}
    assert set(first["axes"]["slew"]) == {"MEAE", "SDAE", "ITAE", "IAE", "max_abs_error", "final_abs_error",
                                          "rms_current_A", "peak_current_A"}
    # realtime bag: pitch does not move -> left out, slew scored on t relative to the first sample
    assert set(data[1]["axes"]) == {"slew"} and "pitch" in data[1]["left_out"]
    assert_metrics(data[1]["axes"]["slew"], expected_slew())
    assert data[1]["mode"] == "realtime"
    lat = data[1]["latency"]["slew"]
    assert lat["turnaround_median_s"] == pytest.approx(3e-4, rel=1e-9)
    assert lat["command_latency_p99_s"] == pytest.approx(4e-4, rel=1e-9)
    assert "command_latency_median_s" not in data[0]["latency"]["slew"]  # lockstep: stamps are sim time
    # controller diagnostics summary: solve times 1..100 us
    st = data[0]["diagnostics"]["controller/slew"]["solve_time_s"]
    assert st["median"] == pytest.approx(50.5e-6) and st["p99"] == pytest.approx(99.01e-6)
    assert data[0]["diagnostics"]["controller/slew"]["deadline_misses"]["last"] == 99
    report = (out / "report.md").read_text()
    assert "| Control Method | MEAE (rad) | SDAE (rad) | ITAE (rad s^2) | IAE (rad s)" in report
    assert "| ctlA |" in report and "| ctlB (realtime) |" in report
    assert "pitch: left out (the reference never moves)" in report
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == ["lock_pitch.png", "lock_slew.png", "rt_pitch.png", "rt_slew.png"]
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    # rerun: the same numbers, byte for byte
    before = {n: (out / n).read_bytes() for n in ("scores.json", "report.md")}
    again = analyze([bags / "lock", bags / "rt"], out)
    assert again == scores
    assert {n: (out / n).read_bytes() for n in ("scores.json", "report.md")} == before


def test_single_bag_scores_is_an_object_and_cli(bags, tmp_path):
    assert main([str(bags / "lock"), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    data = json.loads((tmp_path / "o" / "scores.json").read_text())
    assert isinstance(data, dict) and data["controller"] == "ctlA"
    assert main([str(tmp_path / "nope"), "--out", str(tmp_path / "o2")]) == 2


def test_axes_left_out_follow_the_scenario_file(tmp_path):
    # a bag naming a known scenario: paper_slew moves slew only; a slew whose recorded
    # reference is (wrongly) constant is still scored, pitch is left out
    flat = dict(SLEW, r=np.full(N, 0.5))
    write_bag(tmp_path / "ps", {"slew": flat, "pitch": PITCH}, scenario="paper_slew", controller="c",
              mode="lockstep")
    s = analyze([tmp_path / "ps"], tmp_path / "o", plots=False)[0]
    assert set(s["axes"]) == {"slew"}
    assert s["left_out"]["pitch"] == "scenario paper_slew does not move it"
    assert s["axes"]["slew"]["MEAE"] == pytest.approx(np.mean(np.abs(0.5 - SLEW["y"])), rel=1e-12)


def test_dropped_sample_is_held(tmp_path):
    d = 700
    write_bag(tmp_path / "gap", {"slew": SLEW}, scenario="s", controller="c", mode="lockstep",
              drop={("slew", "valve_current"): {d}})
    run = load_run(tmp_path / "gap")
    assert run.axes["slew"].missing["valve_current"] == 1
    assert np.isnan(run.axes["slew"].u[d])
    s = analyze([tmp_path / "gap"], tmp_path / "o", plots=False)[0]
    m = s["axes"]["slew"]
    assert s["details"]["slew"]["samples_scored"] == N - 1
    assert m["IAE"] == pytest.approx(E0 * N * TS, rel=1e-12)   # the previous sample holds over the gap
    assert m["ITAE"] == pytest.approx(E0 * TS**2 * (N * (N - 1) / 2 - 1), rel=1e-12)


def test_asof_alignment_when_stamps_are_off_grid(tmp_path):
    write_bag(tmp_path / "off", {"slew": SLEW}, scenario="s", controller="c", mode="realtime",
              ref_offset_ns=300_000)
    run = load_run(tmp_path / "off")
    assert run.axes["slew"].alignment["reference"] == "asof"
    np.testing.assert_array_equal(run.axes["slew"].r, SLEW["r"])


def test_unfinished_bag_is_read_to_its_last_chunk(tmp_path):
    w = write_bag(tmp_path / "cut", {"slew": SLEW}, scenario="s", controller="c", mode="lockstep",
                  close=False)
    assert not (tmp_path / "cut" / "metadata.yaml").exists()
    run = load_run(tmp_path / "cut")
    assert not run.finished and run.controller == "c"
    assert run.message_counts == {k: v for k, v in w.topic_counts().items() if v}
    s = analyze([tmp_path / "cut"], tmp_path / "o", plots=False)[0]
    assert_metrics(s["axes"]["slew"], expected_slew())
    assert "unfinished bag" in (tmp_path / "o" / "report.md").read_text()


# --- the whole chain over DDS ----------------------------------------------------------------
def test_recorded_run_scores_like_its_signals(tmp_path, ros_domain):
    import rclpy
    import rosgraph
    from drillarm_msgs_py import conversions as cv

    n = 400
    params = {"out_dir": str(tmp_path), "name": "e2e", "axes": ["slew"], "scenario": "synthetic_e2e",
              "controller": "ctlE", "mode": "lockstep"}
    rec = rosgraph.NodeProcess("drillarm_bringup", "recorder_node", ros_domain, params=params,
                               log_path=tmp_path / "rec.log", node_name="recorder_e2e")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = rclpy.create_node("analysis_e2e_pub", context=ctx)
    try:
        pubs = {tp: node.create_publisher(types.MESSAGE_TYPES[types.kind_of(tp)], tp,
                                          qos.for_kind(types.kind_of(tp)))
                for tp in topics.all_topics(("slew",))}
        # the recorder subscribed (graph discovery) and each publisher matched its reader (endpoint
        # matching, after discovery): a VOLATILE message published before that is lost to it
        deadline = time.monotonic() + 60
        while not all(any(i.node_name == "recorder_e2e_io" for i in node.get_subscriptions_info_by_topic(tp))
                      and pub.get_subscription_count() >= 1 for tp, pub in pubs.items()):
            assert time.monotonic() < deadline, rec.output()
            time.sleep(0.05)
        for j in range(n):
            ns = j * TS_NS
            pubs[topics.CLOCK].publish(cv.clock_msg(ns))
            pubs[topics.ground_truth("slew")].publish(cv.ground_truth_msg(ns, {
                "position": SLEW["y"][j], "velocity": 0.0, "applied_current": SLEW["u"][j],
                "external_load": 0.0, "p1": 3e6, "p2": 2e6}))
            pubs[topics.sensor("slew")].publish(cv.sensor_msg("slew", ns, SLEW["y"][j]))
            pubs[topics.reference("slew")].publish(cv.reference_msg("slew", ns, SLEW["r"][j], 0.1))
            pubs[topics.valve_current("slew")].publish(cv.valve_current_msg("slew", ns, SLEW["u"][j]))
            if j % 100 == 99:  # the controller's divergence monitor fires once, late in the run
                st = "unstable" if j == 299 else "ok"
                pubs[topics.DIAGNOSTICS].publish(cv.diagnostic_array(ns, [cv.diagnostic_status(
                    "controller_node/slew", "drillarm/slew", "WARN" if j == 299 else "OK", st,
                    {"controller_status": st, "solve_time_s": 1e-5})]))
            time.sleep(0.002)
        from rclpy.duration import Duration

        for tp, pub in pubs.items():   # every message in the recorder's reader queue (it drains them)
            assert pub.wait_for_all_acked(Duration(seconds=60)), tp
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        rc = rec.stop()  # SIGINT
    assert rc == 0, rec.output()
    s = analyze([tmp_path / "e2e"], tmp_path / "out", plots=False)[0]
    assert (s["scenario"], s["controller"], s["mode"]) == ("synthetic_e2e", "ctlE", "lockstep")
    m = s["axes"]["slew"]
    assert m["MEAE"] == pytest.approx(E0, rel=1e-9)
    assert m["ITAE"] == pytest.approx(E0 * TS**2 * n * (n - 1) / 2, rel=1e-9)
    assert m["peak_current_A"] == pytest.approx(0.01, rel=1e-12)
    assert s["details"]["slew"]["samples_scored"] == n
    assert s["latency"]["slew"]["n"] == n  # every command matched to its sensor sample
    # reproduce's loop status of a graph run: the same rules as the offline simulator's; a fired
    # divergence monitor (a string value in /diagnostics) makes the run 'unstable'
    from drillarm_sim.reproduce import graph_status
    run = load_run(tmp_path / "e2e")
    assert run.monitor_fired == {"slew": True}
    assert graph_status(run, "slew") == "unstable"
    assert graph_status(replace(run, monitor_fired={}), "slew") == "ok"  # a 1 mrad lag on a ramp
