"""Asynchronous publication for realtime node processes (SPEC 9.1, Publication).

A realtime node process gets ``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS`` from the launcher (and
the test harness, which starts nodes as the launcher does) unless the environment chooses
otherwise; a realtime node that publishes synchronously says so at start. Lockstep runs keep the
default (their speed depends on it: README, Benchmarks).
"""
from __future__ import annotations

import time

import pytest
from drillarm_msgs_py import realtime

VAR = realtime.PUBLICATION_MODE_VAR


def test_process_env_is_asynchronous_in_realtime_only():
    assert realtime.process_env("realtime", {}) == {VAR: "ASYNCHRONOUS"}
    assert realtime.process_env("lockstep", {}) == {}
    assert realtime.process_env("realtime", {VAR: "SYNCHRONOUS"}) == {}  # an explicit choice wins


@pytest.mark.parametrize("environ, warns", [
    ({}, True),
    ({VAR: "SYNCHRONOUS"}, True),
    ({VAR: "ASYNCHRONOUS"}, False),
    ({VAR: "asynchronous"}, False),
    ({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, False),  # not rmw_fastrtps: its own transport
])
def test_publication_warning(environ, warns):
    w = realtime.publication_warning(environ)
    assert (w is not None) == warns
    if warns:
        assert VAR in w and "ASYNCHRONOUS" in w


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
    assert f"{VAR} is" not in out


@pytest.mark.graph
def test_realtime_node_publishing_synchronously_warns(start_node):
    p = start_node("drillarm_plant", "plant_node", {"scenario": "step_slew", "clock_mode": "realtime"},
                   env={VAR: "SYNCHRONOUS"})
    out = _wait_for(p, "real-time settings")
    assert f"{VAR} is SYNCHRONOUS" in out
