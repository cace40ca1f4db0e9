"""The environment of realtime node processes (SPEC 9.1, Publication and Peer loss).

A realtime node process gets ``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS`` and the peer-loss
participant profile (``FASTRTPS_DEFAULT_PROFILES_FILE``, a 2 s lease) from the launcher (and the
test harness, which starts nodes as the launcher does) unless the environment chooses otherwise; a
realtime node started without them says so at start. Lockstep runs keep the defaults (their speed
depends on it: README, Benchmarks).
"""
from __future__ import annotations

import os
import signal
import time

import pytest
import rosgraph
from drillarm_msgs_py import realtime, topics

VAR = realtime.PUBLICATION_MODE_VAR
PROFILE = realtime.PROFILES_VAR
OWN = str(realtime.PEER_LOSS_PROFILE)


def test_process_env_in_realtime_only():
    assert realtime.process_env("realtime", {}) == {VAR: "ASYNCHRONOUS", PROFILE: OWN}
    assert realtime.process_env("lockstep", {}) == {}
    # an explicit choice wins, variable by variable
    assert realtime.process_env("realtime", {VAR: "SYNCHRONOUS"}) == {PROFILE: OWN}
    assert realtime.process_env("realtime", {PROFILE: "/etc/my_profile.xml"}) == {VAR: "ASYNCHRONOUS"}
    assert realtime.process_env("realtime", {VAR: "", PROFILE: ""}) == {VAR: "ASYNCHRONOUS", PROFILE: OWN}


def test_peer_loss_profile_is_shipped_with_a_lease_shorter_than_fast_dds_default():
    lease = realtime.lease_duration_s()
    assert realtime.PEER_LOSS_PROFILE.is_file()
    assert 0.5 <= lease < 20.0  # Fast DDS's default is 20 s; under 0.5 s a busy peer would be dropped


@pytest.mark.parametrize("environ, warns", [
    ({}, [VAR, PROFILE]),
    ({VAR: "SYNCHRONOUS", PROFILE: OWN}, [VAR]),
    ({VAR: "ASYNCHRONOUS"}, [PROFILE]),
    ({VAR: "asynchronous", PROFILE: OWN}, []),
    ({VAR: "ASYNCHRONOUS", PROFILE: OWN, "RMW_IMPLEMENTATION": "rmw_fastrtps_dynamic_cpp"}, []),
    ({VAR: "ASYNCHRONOUS", PROFILE: "/nonexistent/profile.xml"}, [PROFILE]),  # a typo: Fast DDS's default
    ({"RMW_IMPLEMENTATION": ""}, [VAR, PROFILE]),  # empty: the default rmw, rmw_fastrtps_cpp
    ({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, []),  # not rmw_fastrtps: its own transport
])
def test_environment_warnings(environ, warns):
    got = realtime.environment_warnings(environ)
    assert [w.split(" is ", 1)[0] for w in got] == warns
    for w in got:
        assert "the launcher does" in w


def _wait_for(p, text: str, timeout_s: float = 120.0) -> str:
    deadline = time.monotonic() + timeout_s
    while text not in p.output():
        assert p.running() and time.monotonic() < deadline, p.output()
        time.sleep(0.05)
    return p.output()


@pytest.mark.graph
def test_realtime_node_started_as_the_launcher_does_publishes_asynchronously(start_node):
    # the plant waits for its subscribers (none here): it applies its real-time settings and waits
    p = start_node("drillarm_plant", "plant_node", {"scenario": "step_slew", "clock_mode": "realtime"})
    out = _wait_for(p, "real-time settings")
    with open(f"/proc/{p.pid}/environ", "rb") as f:
        env = dict(kv.split(b"=", 1) for kv in f.read().split(b"\0") if b"=" in kv)
    assert env.get(VAR.encode()) == b"ASYNCHRONOUS"
    assert env.get(PROFILE.encode()) == (os.environ.get(PROFILE) or OWN).encode()  # an explicit one wins
    assert f"{VAR} is" not in out and f"{PROFILE} is" not in out


@pytest.mark.graph
def test_realtime_node_publishing_synchronously_warns(start_node):
    p = start_node("drillarm_plant", "plant_node", {"scenario": "step_slew", "clock_mode": "realtime"},
                   env={VAR: "SYNCHRONOUS"})
    out = _wait_for(p, "real-time settings")
    assert f"{VAR} is SYNCHRONOUS" in out


@pytest.mark.graph
def test_killed_realtime_node_leaves_the_graph_within_its_lease(start_node, ros_domain):
    """A SIGKILLed participant says no goodbye: the others drop it when its announced lease runs out.
    With the profile that is ``lease`` (2 s); with Fast DDS's default 20 s. Until then each reliable
    writer keeps sending to its readers (the plant's SCHED_FIFO writer thread: README, Known
    limitations). The bound, half the default lease, is met only if the profile took effect."""
    lease = realtime.lease_duration_s()
    bound = 10.0
    assert lease * 2 < bound < 20.0
    if (os.environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp") not in realtime.FASTRTPS_RMWS:
        pytest.skip("the profile is rmw_fastrtps's")
    p = start_node("drillarm_control", "controller_node", {"clock_mode": "realtime", "axes": ["slew"]},
                   env={PROFILE: OWN})  # this profile, whatever the environment names
    _wait_for(p, "real-time settings")
    with rosgraph.Graph(ros_domain) as g:
        topic = topics.sensor("slew")
        assert g.wait_for_subscribers([topic], 1, timeout_s=60.0, alive=[p]), p.output()
        p.proc.send_signal(signal.SIGKILL)
        p.wait(30.0)
        t_kill = time.monotonic()
        gone = g.spin_until(lambda: g.node.count_subscribers(topic) == 0, timeout_s=bound)
        after = time.monotonic() - t_kill
    assert gone, f"the killed controller's reader still in the graph {after:.1f} s after the kill"


@pytest.mark.parametrize(("value", "ok"), [(0.0, True), (0.0006, True), (0.01, True), (-1e-6, False),
                                            (0.0101, False), (float("nan"), False)])
def test_busy_wait_is_checked_against_its_range(value, ok):
    s = realtime.RealtimeSettings(busy_wait_s=value)
    if ok:
        assert s.validate() is s
    else:
        with pytest.raises(ValueError, match="busy_wait_s"):
            s.validate()


def test_busy_wait_is_reported_when_applied():
    rep = realtime.apply(realtime.RealtimeSettings(priority=0, lock_memory=False, freeze_gc=False,
                                                   busy_wait_s=0.0005))
    assert rep.applied == ["busy wait 0.5 ms before deadlines"] and not rep.warnings


@pytest.mark.graph
def test_realtime_cpus_given_as_a_list_is_applied(start_node):
    # ``-p realtime.cpus:=[0]``: the default, an empty list, must not type the parameter (rclpy would
    # make it a byte array and refuse the integer list: the node did not start)
    p = start_node("drillarm_plant", "plant_node", {"scenario": "step_slew", "clock_mode": "realtime",
                                                    "realtime.cpus": [0], "realtime.priority": 0})
    out = _wait_for(p, "real-time settings")
    assert "real-time settings: CPUs [0]" in out, out
    assert os.sched_getaffinity(p.pid) == {0}
