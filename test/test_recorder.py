"""recorder_node over real DDS: a real recorder_node process, a publisher node in this process.

The bags are read back with both independent readers: rosbags' rosbag2 Reader (with types
parsed from the bag's own ros2msg schemas) and mcap's reader with mcap_ros2's decoder.
Nodes are started with test/rosgraph.py (``ros2 run`` semantics, leased ROS_DOMAIN_ID).
"""
from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
import rclpy
import rosgraph
import yaml
from drillarm_bringup.bag import (
    BagWriter,
    is_finished,
    iter_raw_unfinished,
    message_definition,
    read_metadata,
    share_dir,
)
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import qos, topics, types
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

AXES = ("slew", "pitch")
PERIOD_NS = 1_000_000
PERIODIC = [t for t in topics.all_topics(AXES) if types.kind_of(t) in types.PERIODIC_KINDS]


class RecorderProcess:
    """recorder_node as a subprocess (rosgraph.NodeProcess), its output in a log file."""

    def __init__(self, tmp: Path, domain_id: int, name: str, **params: object) -> None:
        self.out_dir = tmp / "bags"
        self.bag_dir = self.out_dir / name
        p = {"out_dir": str(self.out_dir), "name": name, "axes": list(AXES), "scenario": "test_scn",
             "controller": "test_ctl", "mode": "lockstep", **params}
        # a node name per run: a killed recorder stays in the DDS graph until its lease ends
        self.node_name = f"recorder_{name}"
        self.node = rosgraph.NodeProcess("drillarm_bringup", "recorder_node", domain_id, params=p,
                                         log_path=tmp / f"{name}.log", node_name=self.node_name)
        self.proc = self.node.proc
        _STARTED.append(self)

    def log(self) -> str:
        return self.node.output()

    def wait_log(self, text: str, timeout: float = 30.0) -> None:
        if self.node.wait_for_output(text, timeout) is None:
            rc = self.node.returncode
            raise AssertionError(f"no {text!r} in the recorder log (exit {rc}):\n{self.log()}")

    def stop(self, sig: int, timeout: float = 30.0) -> int:
        self.proc.send_signal(sig)
        rc = self.node.wait(timeout)
        if rc is None:
            self.node.kill()
            raise AssertionError(f"recorder did not exit after signal {sig}:\n{self.log()}")
        return rc


_STARTED: list[RecorderProcess] = []


@pytest.fixture(autouse=True)
def _no_recorder_left():
    """A test that fails before it stops its recorder must not leave the process running: three
    left by failed runs of the SIGKILL test kept recording for hours, a core's share of load on the
    tests and benchmarks after them."""
    yield
    while _STARTED:
        r = _STARTED.pop()
        if r.proc.poll() is None:
            r.node.kill()


@pytest.fixture(scope="module")
def domain():
    with rosgraph.lease_domain() as lease:
        yield lease.domain_id


@pytest.fixture(scope="module")
def pubgraph(domain):
    """A test node with a publisher on every recorded topic (contract QoS)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("recorder_test_pub", context=ctx)
    pubs = {t: node.create_publisher(types.MESSAGE_TYPES[types.kind_of(t)], t, qos.for_kind(types.kind_of(t)))
            for t in topics.all_topics(AXES)}
    yield node, pubs
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def wait_matched(node, rec: RecorderProcess, pubs, timeout: float = 60.0) -> None:
    """Until this recorder (its ``<name>_io`` node) subscribes to every topic and every publisher of
    ``pubs`` has matched every subscription the graph shows on its topic (a VOLATILE sample published
    before its writer has matched a reader is lost to that reader; graph discovery comes first, the
    endpoint matching after it)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        infos = {t: node.get_subscriptions_info_by_topic(t) for t in topics.all_topics(AXES)}
        seen = all(any(i.node_name == rec.node_name + "_io" for i in lst) for lst in infos.values())
        matched = all(pubs[t].get_subscription_count() >= len(lst) for t, lst in infos.items() if t in pubs)
        if seen and matched:
            return
        time.sleep(0.05)
    raise AssertionError(f"{rec.node_name} subscriptions not discovered or not matched:\n{rec.log()}")


def wait_acked(pubs, timeout: float = 60.0) -> None:
    """Until every reader has acknowledged every message of ``pubs`` (it is in the recorder's reader
    queue then, and the recorder drains its queues before it closes the bag)."""
    from rclpy.duration import Duration

    end = time.monotonic() + timeout
    for t, pub in pubs.items():
        left = max(end - time.monotonic(), 0.0)
        assert pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))), f"{t}: not acknowledged"


def sample_messages(k: int) -> dict[str, object]:
    """One period's messages with values that encode k (to check read-back values)."""
    ns = k * PERIOD_NS
    out: dict[str, object] = {topics.CLOCK: cv.clock_msg(ns)}
    for i, a in enumerate(AXES):
        base = 1000.0 * i + k
        out[topics.sensor(a)] = cv.sensor_msg(a, ns, base)
        out[topics.pressure(a)] = cv.pressure_msg(ns, base + 0.25, base + 0.5)
        out[topics.valve_current(a)] = cv.valve_current_msg(a, ns, 1e-5 * base)
        out[topics.ground_truth(a)] = cv.ground_truth_msg(
            ns, {f: base + j for j, f in enumerate(types.GROUND_TRUTH_FIELDS)})
        out[topics.reference(a)] = cv.reference_msg(a, ns, base, -base)
        out[topics.estimate(a)] = cv.estimate_msg(ns, [base, 1.0, 2.0, 3.0])
    return out


def publish_run(pubs, ks, pace_s: float = 0.002, diag_every: int = 100) -> dict[str, int]:
    """Publish the periods ``ks``; returns messages sent per topic (test diagnostics included)."""
    sent = dict.fromkeys(pubs, 0)
    for k in ks:
        for t, m in sample_messages(k).items():
            pubs[t].publish(m)
            sent[t] += 1
        if k % diag_every == 0:
            st = cv.diagnostic_status("test_pub", "test", "OK", f"k={k}", {"k": k})
            pubs[topics.DIAGNOSTICS].publish(cv.diagnostic_array(k * PERIOD_NS, [st]))
            sent[topics.DIAGNOSTICS] += 1
        time.sleep(pace_s)
    return sent


def rosbags_messages(bag_dir: Path):
    """(topic, stamp-free decoded msg, log time) via rosbags, types from the bag's schemas."""
    store = get_typestore(Stores.EMPTY)
    out = []
    with RosbagsReader(bag_dir) as r:
        for c in r.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        counts = {c.topic: c.msgcount for c in r.connections}
        for c, t, raw in r.messages():
            out.append((c.topic, store.deserialize_cdr(raw, c.msgtype), t))
    return out, counts


def mcap_messages(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        msgs = [(ch.topic, dec, msg, sch) for sch, ch, msg, dec in reader.iter_decoded_messages()]
    return header, summary, meta, msgs


def test_definitions_have_rosbag2_layout():
    d = message_definition("sensor_msgs/msg/JointState")
    sep = "\n" + "=" * 80 + "\n"
    # the top-level text is the installed .msg file, verbatim
    assert d.split(sep)[0] == (share_dir("sensor_msgs") / "msg" / "JointState.msg").read_text()
    assert d.count(sep + "MSG: std_msgs/Header\n") == 1
    assert d.count(sep + "MSG: builtin_interfaces/Time\n") == 1
    diag = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    assert diag.count("MSG: diagnostic_msgs/DiagnosticStatus\n") == 1
    assert diag.count("MSG: diagnostic_msgs/KeyValue\n") == 1
    # an independent parser accepts it and finds every type
    parsed = get_types_from_msg(diag, "diagnostic_msgs/msg/DiagnosticArray")
    assert {"diagnostic_msgs/msg/KeyValue", "std_msgs/msg/Header",
            "builtin_interfaces/msg/Time"} <= set(parsed)


def test_reader_qos_keeps_every_matching_policy_of_the_contract():
    from drillarm_bringup.recorder_node import reader_qos
    for kind in ("sensor", "clock", "diagnostics"):
        c = qos.for_kind(kind)
        r = reader_qos(c, 10000)
        for attr in ("history", "reliability", "durability", "deadline", "lifespan", "liveliness",
                     "liveliness_lease_duration", "avoid_ros_namespace_conventions"):
            assert getattr(r, attr) == getattr(c, attr), attr
        assert r.depth == 10000
        assert reader_qos(c, 1).depth == c.depth  # never shallower than the publishers' queue


def test_truncated_file_reads_a_prefix(tmp_path):
    """A killed writer's file cut anywhere: the readable part is a prefix of what was written."""
    w = BagWriter(tmp_path / "b", chunk_size=2048)
    cid = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", [qos.CLOCK])
    for k in range(400):
        w.write(cid, 10**9 + k, k, k.to_bytes(4, "little") + b"\x00" * 8)
    w.close()
    full = (tmp_path / "b" / "b_0.mcap").read_bytes()
    written = [m.data for m in iter_raw_unfinished(tmp_path / "b" / "b_0.mcap")]
    assert len(written) == 400
    counts = []
    for cut in range(0, len(full), 97):
        path = tmp_path / f"cut_{cut}.mcap"
        path.write_bytes(full[:cut])
        got = [m.data for m in iter_raw_unfinished(path)] if cut >= 8 else []
        assert got == written[:len(got)]
        counts.append(len(got))
    assert counts == sorted(counts)  # more file, never fewer messages
    assert counts[0] == 0 and counts[-1] == 400 and any(0 < c < 400 for c in counts)


def test_record_sigint_both_readers(pubgraph, domain, tmp_path):
    node, pubs = pubgraph
    rec = RecorderProcess(tmp_path, domain, "run_a")
    rec.wait_log("recording")
    wait_matched(node, rec, pubs)
    t_start = time.time_ns()
    n = 300
    sent = publish_run(pubs, range(n))
    wait_acked(pubs)
    t_end = time.time_ns()
    assert rec.stop(signal.SIGINT) == 0, rec.log()
    log = rec.log()
    assert "bag finalised" in log and "GAPS" not in log, log

    bag = rec.bag_dir
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_a_0.mcap"]
    info = read_metadata(bag)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"]
    assert info["relative_file_paths"] == ["run_a_0.mcap"]
    assert info["custom_data"]["scenario"] == "test_scn" and info["custom_data"]["mode"] == "lockstep"
    assert info["custom_data"]["controller"] == "test_ctl"
    per_topic = {x["topic_metadata"]["name"]: x["message_count"] for x in info["topics_with_message_count"]}
    assert set(per_topic) == set(topics.all_topics(AXES))
    for t in PERIODIC:
        assert per_topic[t] == sent[t] == n
    for x in info["topics_with_message_count"]:
        tm = x["topic_metadata"]
        assert tm["type"] == types.TYPE_NAMES[types.kind_of(tm["name"])]
        assert tm["serialization_format"] == "cdr"
        assert tm["type_description_hash"].startswith("RIHS01_")
        (prof,) = tm["offered_qos_profiles"]
        want = qos.for_kind(types.kind_of(tm["name"]))
        assert prof["reliability"] == want.reliability.name.lower() and prof["depth"] == want.depth
        assert prof["history"] == "keep_last" and prof["durability"] == want.durability.name.lower()

    # --- reader 1: rosbags ------------------------------------------------------------------
    rb, rb_counts = rosbags_messages(bag)
    assert len(rb) == info["message_count"] == sum(per_topic.values()) == info["files"][0]["message_count"]
    assert rb_counts == per_topic
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(t for _, _, t in rb)
    assert info["duration"]["nanoseconds"] == max(t for _, _, t in rb) - min(t for _, _, t in rb)
    sensor_vals = sorted(m.position[0] for tp, m, _ in rb if tp == topics.sensor("pitch"))
    assert sensor_vals == [1000.0 + k for k in range(n)]
    test_diag = [m for tp, m, _ in rb if tp == topics.DIAGNOSTICS and m.status[0].name == "test_pub"]
    assert len(test_diag) == sent[topics.DIAGNOSTICS]
    rec_diag = [m for tp, m, _ in rb if tp == topics.DIAGNOSTICS and m.status[0].name == "recorder"]
    assert rec_diag, "the recorder publishes its status on /diagnostics"

    # --- reader 2: mcap + mcap_ros2 ---------------------------------------------------------
    header, summary, meta, msgs = mcap_messages(bag / "run_a_0.mcap")
    assert header.profile == "ros2"
    assert len(msgs) == len(rb)
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {s.name for s in summary.schemas.values()} == set(types.TYPE_NAMES.values())
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        profiles = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert profiles[0]["reliability"] == "reliable"
    assert meta["drillarm"]["scenario"] == "test_scn" and meta["drillarm"]["axes"] == "slew,pitch"
    assert yaml.safe_load(meta["rosbag2"]["serialized_metadata"])["message_count"] == len(msgs)
    by_topic: dict[str, list] = {}
    for tp, dec, msg, _ in msgs:
        by_topic.setdefault(tp, []).append((dec, msg))
    gt = by_topic[topics.ground_truth("slew")]
    assert [d.position[types.GROUND_TRUTH_FIELDS.index("p1")] for d, _ in gt] == [k + 4.0 for k in range(n)]
    for tp in PERIODIC:
        for dec, msg in by_topic[tp]:
            stamp = dec.clock if tp == topics.CLOCK else dec.header.stamp
            # publish_time is the message's stamp, log_time the wall-clock receive time
            assert msg.publish_time == stamp.sec * 10**9 + stamp.nanosec
            assert t_start <= msg.log_time <= t_end


def test_sigterm_finalises(pubgraph, domain, tmp_path):
    node, pubs = pubgraph
    rec = RecorderProcess(tmp_path, domain, "run_term")
    rec.wait_log("recording")
    wait_matched(node, rec, pubs)
    sent = publish_run(pubs, range(50))
    wait_acked(pubs)
    assert rec.stop(signal.SIGTERM) == 0, rec.log()
    assert (rec.bag_dir / "metadata.yaml").is_file()
    rb, counts = rosbags_messages(rec.bag_dir)
    assert counts[topics.sensor("slew")] == sent[topics.sensor("slew")] == 50


def _streamed_counts(path) -> dict[str, int]:
    """Messages per topic that mcap's streaming reader gets from a bag being written (complete chunks;
    a chunk in progress ends the stream)."""
    got: dict[str, int] = {}
    if not path.exists():
        return got
    with open(path, "rb") as f:
        try:
            for _sch, ch, _msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                got[ch.topic] = got.get(ch.topic, 0) + 1
        except Exception:  # noqa: BLE001 - the chunk in progress, cut off
            pass
    return got


def test_sigkill_keeps_complete_chunks(pubgraph, domain, tmp_path):
    node, pubs = pubgraph
    rec = RecorderProcess(tmp_path, domain, "run_kill", chunk_size_kib=16, flush_period_s=0.3)
    rec.wait_log("recording")
    wait_matched(node, rec, pubs)
    n1 = 200
    publish_run(pubs, range(n1))
    wait_acked(pubs)
    path = rec.bag_dir / "run_kill_0.mcap"
    # everything so far in complete chunks on disk (the recorder flushes every 0.3 s; read, not assumed)
    deadline = time.monotonic() + 60
    while min(_streamed_counts(path).get(t, 0) for t in PERIODIC) < n1:
        assert time.monotonic() < deadline, (_streamed_counts(path), rec.log())
        time.sleep(0.1)
    publish_run(pubs, range(n1, n1 + 100), pace_s=0.0005)  # and a chunk in progress
    assert rec.stop(signal.SIGKILL) == -signal.SIGKILL
    assert not (rec.bag_dir / "metadata.yaml").exists()
    assert not is_finished(path)  # no summary / footer
    with pytest.raises(Exception):  # noqa: B017 - the seeking reader needs the footer
        with open(path, "rb") as f:
            make_reader(f).get_summary()
    # mcap's streaming reader reads every complete chunk; a truncated tail ends the stream
    decoded: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
        try:
            for _sch, ch, _msg, dec in reader.iter_decoded_messages(log_time_order=False):
                decoded.setdefault(ch.topic, []).append(dec)
        except Exception:  # noqa: BLE001 - the chunk in progress was cut off
            pass
    for t in PERIODIC:
        got = len(decoded.get(t, []))
        assert n1 <= got <= n1 + 100, (t, got)
    stamps = [d.header.stamp.nanosec + d.header.stamp.sec * 10**9 for d in decoded[topics.sensor("slew")]]
    assert stamps[:n1] == [k * PERIOD_NS for k in range(n1)]


def test_parameters_are_described_and_fixed_at_start(domain, tmp_path):
    """What `ros2 param describe` / `set` show on a running recorder: every parameter has a description
    (from RecorderParams' schema), and a run-time set is refused (out_dir used to report success and do
    nothing)."""
    from dataclasses import fields

    from drillarm_bringup.recorder_node import RecorderParams

    rec = RecorderProcess(tmp_path, domain, "run_params")
    rec.wait_log("recording")
    g = rosgraph.Graph(domain, name="recorder_params_probe")
    try:
        names = [f.name for f in fields(RecorderParams)]
        desc = g.describe_parameters(f"/{rec.node_name}", names)
        for n in names:
            assert len(desc[n].description) > 10 and desc[n].read_only, (n, desc[n])
        assert desc["period_s"].floating_point_range[0].to_value == 10.0
        assert "one of: none, zstd, lz4" in desc["compression"].additional_constraints
        (res,) = g.set_parameters(f"/{rec.node_name}", {"out_dir": str(tmp_path / "elsewhere")})
        assert not res.successful and "read-only" in res.reason, res.reason
    finally:
        g.close()
        rec.stop(signal.SIGINT)


def test_existing_bag_is_never_overwritten(domain, tmp_path):
    bag = tmp_path / "bags" / "taken"
    bag.mkdir(parents=True)
    (bag / "keep.txt").write_text("precious")
    rec = RecorderProcess(tmp_path, domain, "taken")
    rc = rec.node.wait(30)
    assert rc == 2
    assert "exists already" in rec.log() and "refusing to overwrite" in rec.log()
    assert sorted(p.name for p in bag.iterdir()) == ["keep.txt"]
    assert (bag / "keep.txt").read_text() == "precious"


def test_gaps_and_late_messages_are_counted(pubgraph, domain, tmp_path):
    node, pubs = pubgraph
    rec = RecorderProcess(tmp_path, domain, "run_gaps", diagnostics_period_s=0.2)
    rec.wait_log("recording")
    wait_matched(node, rec, pubs)
    skip = {10, 11, 50}
    sensor = topics.sensor("slew")
    for k in range(100):
        if k not in skip:
            pubs[sensor].publish(cv.sensor_msg("slew", k * PERIOD_NS, 0.0))
        pubs[topics.CLOCK].publish(cv.clock_msg(k * PERIOD_NS))
        time.sleep(0.002)
    pubs[sensor].publish(cv.sensor_msg("slew", 20 * PERIOD_NS, 0.0))  # a stale (late) stamp
    wait_acked(pubs)
    assert rec.stop(signal.SIGINT) == 0
    log = rec.log()
    assert "GAPS/LATE" in log
    row = next(line.split() for line in log.splitlines() if line.startswith(sensor))
    assert row[1:4] == ["98", "3", "1"]          # count, gaps, late
    clock_row = next(line.split() for line in log.splitlines() if line.startswith("/clock "))
    assert clock_row[1:4] == ["100", "0", "0"]
    # the same numbers went out on /diagnostics (and so into the bag itself)
    rb, _ = rosbags_messages(rec.bag_dir)
    last = [m.status[0] for tp, m, _ in rb if tp == topics.DIAGNOSTICS and m.status[0].name == "recorder"][-1]
    vals = {kv.key: kv.value for kv in last.values}
    assert vals["gaps"] == "3" and vals["late"] == "1" and vals[f"gaps {sensor}"] == "3"


def test_subscriptions_use_the_contract_qos(pubgraph, domain, tmp_path):
    node, _ = pubgraph
    rec = RecorderProcess(tmp_path, domain, "run_qos")
    rec.wait_log("recording")
    try:
        deadline = time.monotonic() + 20
        infos = {}
        while time.monotonic() < deadline:
            infos = {t: [i for i in node.get_subscriptions_info_by_topic(t)
                         if i.node_name == rec.node_name + "_io"]  # the polled subscriptions' node
                     for t in topics.all_topics(AXES)}
            if all(infos.values()):
                break
            time.sleep(0.1)
        for t, lst in infos.items():
            assert lst, f"recorder does not subscribe to {t}"
            want = qos.for_kind(types.kind_of(t))
            got = lst[0].qos_profile
            assert got.reliability == want.reliability == ReliabilityPolicy.RELIABLE
            assert got.durability == want.durability
            latched = types.kind_of(t) == "trajectory_status"
            want_d = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
            assert got.durability == want_d
    finally:
        assert rec.stop(signal.SIGINT) == 0
