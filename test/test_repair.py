"""``repair``: a killed recorder's bag becomes a finalised bag that indexed readers open.

Real recorder: recorder_node is SIGKILLed mid-run (realtime graph), its bag is repaired with
``ros2 run drillarm_bringup repair`` (the executable found through the ament index), and the
repaired file is opened with readers that need the summary: ``mcap``'s seeking reader
(``make_reader`` on a seekable file: summary, statistics, chunk indexes) and ``rosbags``'
rosbag2 Reader (metadata.yaml + file). It holds exactly the messages (topic, log time,
publish time, bytes) that ``mcap``'s streaming reader recovers from the original, its
metadata.yaml counts match, the original is byte for byte unchanged, a second repair into
the same folder refuses, and ``analyze`` on the killed bag names the command to run.

Without ROS: a file cut inside a record (a kill during a write) is repaired up to the last
complete record; a finalised bag needs no repair; input that is not MCAP is refused.
"""
from __future__ import annotations

import hashlib
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest
import rosgraph
import yaml
from drillarm_bringup import bag as baglib
from drillarm_bringup import repair
from faultkit import Run, write_scenario
from mcap.exceptions import McapError
from mcap.reader import SeekingReader, make_reader

pytestmark = pytest.mark.timeout(600)


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _streamed(mcap: Path) -> Counter:
    """(topic, log time, publish time, bytes) of every message mcap's stream reader recovers."""
    return Counter((m.topic, m.log_time_ns, m.publish_time_ns, m.data)
                   for m in baglib.iter_raw_unfinished(mcap))


def _indexed(mcap: Path) -> tuple[Counter, object]:
    """The same through mcap's seeking reader, which needs the summary (and chunk indexes)."""
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        assert isinstance(reader, SeekingReader)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None and summary.chunk_indexes
        got = Counter((ch.topic, m.log_time, m.publish_time, m.data)
                      for _, ch, m in reader.iter_messages(log_time_order=True))
    return got, summary


def _check_repaired(out: Path, expected: Counter) -> dict:
    mcap = baglib.mcap_files(out)[0]
    assert baglib.is_finished(mcap)
    got, summary = _indexed(mcap)
    assert got == expected, "the repaired bag does not hold exactly the recovered messages"
    assert summary.statistics.message_count == sum(expected.values())
    per_topic = Counter(t for (t, *_rest), n in expected.items() for _ in range(n))
    by_channel = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert {t: n for t, n in by_channel.items() if n} == dict(per_topic)
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == sum(expected.values())
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
            if t["message_count"]} == dict(per_topic)
    assert info["files"][0]["message_count"] == info["message_count"]
    log_times = [k[1] for k in expected]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(log_times)
    assert info["duration"]["nanoseconds"] == max(log_times) - min(log_times)
    # rosbags' rosbag2 reader (independent of mcap): opens metadata.yaml + the indexed file
    from rosbags.rosbag2 import Reader

    with Reader(out) as r:
        assert r.message_count == info["message_count"]
        n = Counter(conn.topic for conn, _, _ in r.messages())
    assert dict(n) == dict(per_topic)
    return info


def test_killed_recorder_bag_is_repaired(tmp_path, ros_domain):
    scn = write_scenario(tmp_path, duration_s=4.0)
    run = Run(ros_domain, tmp_path, scn, mode="realtime")
    try:
        rec = run.start_recorder(name="bag")
        run.start_controller()
        run.start_plant()
        run.wait_started()
        # more than 500 messages of the run in complete chunks on disk (the recorder flushes every
        # flush_period_s, 1 s: read, not assumed)
        src = run.bag("bag") / "bag_0.mcap"
        deadline = time.monotonic() + 120
        while not (src.exists() and sum(_streamed(src).values()) > 500):
            assert time.monotonic() < deadline and rec.running(), run.logs()
            time.sleep(0.2)
        rec.kill()
    finally:
        run.stop_all()
    killed = run.bag("bag")
    before = _digest(killed)
    src = killed / "bag_0.mcap"
    assert not baglib.is_finished(src) and not (killed / "metadata.yaml").exists()
    with open(src, "rb") as f, pytest.raises(McapError):  # no footer: what an indexed reader meets
        make_reader(f).get_summary()
    expected = _streamed(src)
    assert sum(expected.values()) > 500

    # analyze on the killed bag says what to run
    from drillarm_bringup.analysis import load_run, report_markdown, score_run

    s = score_run(load_run(killed))
    assert "ros2 run drillarm_bringup repair" in report_markdown([s], {})
    ana = subprocess.run([str(rosgraph.executable("drillarm_bringup", "analyze")), str(killed), "--out",
                          str(tmp_path / "ana"), "--no-plots"], capture_output=True, text=True, timeout=300)
    assert ana.returncode == 0, ana.stderr
    assert f"ros2 run drillarm_bringup repair {killed}" in ana.stdout + ana.stderr

    exe = str(rosgraph.executable("drillarm_bringup", "repair"))
    res = subprocess.run([exe, str(killed)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    out = killed.with_name("bag_repaired")
    info = _check_repaired(out, expected)
    assert info["custom_data"]["mode"] == "realtime" and info["custom_data"]["repaired_from"] == "bag_0.mcap"
    assert _digest(killed) == before, "repair touched the original"
    # the run description and the schemas came along
    assert baglib.mcap_metadata(baglib.mcap_files(out)[0])["drillarm"]["scenario"] == str(scn)
    assert baglib.read_schemas(baglib.mcap_files(out)[0]) == baglib.read_schemas(src)
    # the repaired bag analyses as a finished bag
    assert load_run(out).finished
    # never over an existing folder (nor the original); --out elsewhere works
    again = subprocess.run([exe, str(killed)], capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "exists" in again.stderr
    assert subprocess.run([exe, str(killed), "--out", str(killed)], capture_output=True, text=True,
                          timeout=300).returncode == 2
    other = subprocess.run([exe, str(src), "--out", str(tmp_path / "elsewhere")], capture_output=True,
                           text=True, timeout=300)
    assert other.returncode == 0, other.stderr
    _check_repaired(tmp_path / "elsewhere", expected)
    assert _digest(killed) == before
    # a finalised bag: nothing to do, nothing written
    fin = subprocess.run([exe, str(out), "--out", str(tmp_path / "x")], capture_output=True, text=True,
                         timeout=300)
    assert fin.returncode == 0 and "nothing to repair" in fin.stdout and not (tmp_path / "x").exists()


# --- without ROS ---------------------------------------------------------------------------------
def _small_bag(folder: Path, n: int = 3000) -> Path:
    w = baglib.BagWriter(folder, chunk_size=4096, custom_data={"mode": "lockstep"})
    w.add_metadata("drillarm", {"scenario": "unit", "mode": "lockstep"})
    cid = w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    for i in range(n):
        stamp = i * 1_000_000
        sec, nsec = divmod(stamp, 10**9)
        data = bytes([0, 1, 0, 0]) + sec.to_bytes(4, "little") + nsec.to_bytes(4, "little")
        w.write(cid, 10**18 + stamp, stamp, data, i)
    w.flush()
    return folder / f"{folder.name}_0.mcap"  # not closed: no summary, like a killed writer


def test_file_cut_inside_a_record_is_repaired_to_its_last_complete_record(tmp_path):
    src = _small_bag(tmp_path / "whole")
    raw = src.read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut_0.mcap").write_bytes(raw[:len(raw) - 1000])  # inside the last chunk
    expected = _streamed(cut / "cut_0.mcap")
    assert 0 < sum(expected.values()) < 3000
    res = repair.repair_bag(cut)
    assert res.truncated and res.messages == sum(expected.values())
    _check_repaired(tmp_path / "cut_repaired", expected)
    assert (cut / "cut_0.mcap").read_bytes() == raw[:len(raw) - 1000]


def test_refuses_what_it_cannot_repair(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk_0.mcap").write_bytes(b"not an mcap file at all")
    assert repair.main([str(tmp_path / "junk")]) == 2
    assert not (tmp_path / "junk_repaired").exists()
    assert repair.main([str(tmp_path / "missing")]) == 2
