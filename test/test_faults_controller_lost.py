"""Fault: controller_node killed (SIGKILL) in the middle of a move, through the launcher.

The real graph (plant_node, controller_node, recorder_node as processes) runs the fault_move
scenario; the controller process is killed at the time of peak speed. Asserted:

- realtime (``python -m drillarm_bringup.launcher``): the plant's watchdog centres the valves
  within its timeout of the last command, the arm comes to rest; the launcher keeps plant and
  recorder running for its grace period, then stops everything and exits 1 naming the dead
  node; the bag is finalised and readable by an independent reader (rosbags).
- lockstep (``run_graph``): after ``lockstep_timeout_s`` without an answer the plant centres
  the valves and free-runs; run_graph raises LaunchError; the bag is finalised.

Figures: stopping distance (rad / m, from the kill to rest) and time, per axis and mode.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import psutil
import pytest
import rosgraph
from drillarm_bringup import bag as baglib
from faultkit import (
    FAULT_CONTROLLER,
    MID_MOVE_S,
    first_at_rest,
    load,
    log_time,
    raw_series,
    record_figure,
    write_scenario,
)
from rosbags.rosbag2 import Reader as RosbagsReader

pytestmark = [pytest.mark.timeout(600), pytest.mark.graph]

WATCHDOG_S = 0.05          # plant default watchdog_timeout_s (realtime)
LOCKSTEP_TIMEOUT_S = 1.0   # plant default lockstep_timeout_s
GRACE_S = 8.0
"""Lockstep kill: how long the launcher keeps plant and recorder after the death beyond the plant's
lockstep timeout, s (the launcher's default is 2 s; the plant must have logged the loss within it)."""
V_REST = {"slew": 2e-3, "pitch": 5e-4}
"""At rest: |v| below this (rad/s, m/s) for 0.1 s; well below the 0.19 rad/s / 0.045 m/s of the move
(a centred valve still leaks a slow creep under load)."""


def _controller_child(parent_pid: int, timeout_s: float = 120.0) -> psutil.Process:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for c in psutil.Process(parent_pid).children(recursive=True):
            try:
                if any("controller_node" in part for part in c.cmdline()):
                    return c
            except psutil.NoSuchProcess:
                continue
        time.sleep(0.1)
    raise AssertionError("controller_node process not found")


def _node_children(parent_pid: int, n: int = 3, timeout_s: float = 60.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while True:
        kids = [c.pid for c in psutil.Process(parent_pid).children()]
        if len(kids) >= n or time.monotonic() > deadline:
            return kids
        time.sleep(0.05)


def _running(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _stopping(bag, kill_ns: int, mode: str) -> dict[str, dict[str, float]]:
    """Per axis: speed at the kill, distance and time from the kill to rest, time to 0 A."""
    run = load(bag)
    cmd_st, cmd_rc, _ = raw_series(bag, "/drillarm/slew/valve_current")
    out = {}
    for a, ax in run.axes.items():
        i_kill = int(np.searchsorted(ax.stamp_ns, kill_ns)) if mode == "realtime" else \
            int(np.searchsorted(ax.stamp_ns, cmd_st.max())) + 1  # lockstep: the first unanswered sample
        assert i_kill < ax.t.size - 200, f"{a}: the bag ends too soon after the kill"
        # every applied current is finite and within the limit, before and after
        assert np.all(np.isfinite(ax.u_applied)) and np.max(np.abs(ax.u_applied)) <= 0.020
        zero = np.flatnonzero(ax.u_applied[i_kill:] == 0.0)
        assert zero.size, f"{a}: the valve was never centred after the kill"
        i_zero = i_kill + int(zero[0])
        assert np.all(ax.u_applied[i_zero:] == 0.0), f"{a}: current applied again after centring"
        i_rest = first_at_rest(ax.v, i_zero, V_REST[a])
        assert i_rest is not None, f"{a}: never at rest after the valve was centred (v end {ax.v[-1]:.3g})"
        out[a] = {"speed_at_kill": float(abs(ax.v[i_kill])),
                  "stop_distance": float(abs(ax.y[i_rest] - ax.y[i_kill])),
                  "stop_time_s": float(ax.t[i_rest] - ax.t[i_kill]),
                  "valve_centred_after_s": float(ax.t[i_zero] - ax.t[i_kill]),
                  "creep_after_rest": float(abs(ax.y[-1] - ax.y[i_rest]))}
        if out[a]["speed_at_kill"] <= 10 * V_REST[a]:
            # the kill is timed on the wall clock; on a slow machine it can miss the move (SPEC 9.2)
            pytest.skip(f"{a}: the kill came when the axis was not moving: {out[a]}")
    return out


def _check_bag_finalised(bag) -> None:
    mcap = baglib.mcap_files(bag)[0]
    assert (bag / "metadata.yaml").is_file() and baglib.is_finished(mcap), "bag not finalised"
    with RosbagsReader(bag) as r:  # independent reader
        counts = {c.topic: c.msgcount for c in r.connections}
        assert counts["/drillarm/slew/ground_truth"] > 1000 and sum(counts.values()) == r.message_count


def test_realtime_controller_killed_launcher(tmp_path):
    scn = write_scenario(tmp_path, duration_s=6.0)
    out = tmp_path / "runs"
    with rosgraph.lease_domain() as lease:
        env = rosgraph.ros_env(lease.domain_id)
        log = open(tmp_path / "launcher.log", "w")  # noqa: SIM115 - closed below
        t_launch = time.monotonic()
        proc = subprocess.Popen([sys.executable, "-m", "drillarm_bringup.launcher", "--scenario", str(scn),
                                 "--mode", "realtime", "--controller", FAULT_CONTROLLER, "--out", str(out),
                                 "--no-analysis", "--no-progress"],
                                env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            ctrl = _controller_child(proc.pid)
            nodes = _node_children(proc.pid)
            plant_log = out / "logs" / f"fault_move_{FAULT_CONTROLLER}_realtime" / "plant_node.log"
            deadline = time.monotonic() + 180
            while "graph ready" not in (plant_log.read_text() if plant_log.exists() else ""):
                assert time.monotonic() < deadline and proc.poll() is None, "the plant never started"
                time.sleep(0.02)
            time.sleep(MID_MOVE_S)  # realtime: scenario time ~ wall time since the start
            kill_ns = time.time_ns()
            t_kill = time.monotonic()
            os.kill(ctrl.pid, signal.SIGKILL)
            rc = proc.wait(120)
            t_exit = time.monotonic()
        finally:
            if proc.poll() is None:
                proc.kill()
            log.close()
    text = (tmp_path / "launcher.log").read_text()
    assert rc == 1, text
    assert "controller_node exited with code -9 before the scenario ended" in text, text
    # plant and recorder ran on for the grace period (2 s), then were stopped: no node is left
    assert len(nodes) == 3 and not [p for p in nodes if _running(p)], nodes
    bag = out / f"fault_move_{FAULT_CONTROLLER}_realtime"
    _check_bag_finalised(bag)
    run = load(bag)
    gt_after_kill = {a: float(ax.t[-1] - ax.t[np.searchsorted(ax.stamp_ns, kill_ns)])
                     for a, ax in run.axes.items()}
    assert min(gt_after_kill.values()) >= 1.5, f"grace period not in the bag: {gt_after_kill}"
    figs = _stopping(bag, kill_ns, "realtime")
    for a, f in figs.items():
        # the watchdog centres within its timeout of the last command (+ scheduling slack on a loaded
        # machine, measured from the kill, which comes a little after the last command)
        assert f["valve_centred_after_s"] < WATCHDOG_S + 0.2, (a, f)
    record_figure("controller_killed_realtime", "controller_node SIGKILL mid-move (realtime)",
                  "plant watchdog centres the valves, arm stops; launcher keeps plant+recorder 2 s, "
                  "then stops all and exits 1; bag finalised",
                  {"axes": figs, "watchdog_timeout_s": WATCHDOG_S, "launcher_exit_code": rc,
                   "launcher_exit_after_kill_s": round(t_exit - t_kill, 3),
                   "bag_s_after_kill": gt_after_kill, "run_wall_s": round(t_exit - t_launch, 1)})


@pytest.mark.realtime   # after the kill the plant free-runs on the wall clock: run alone (SPEC 9.2)
def test_lockstep_controller_killed_run_graph(tmp_path, monkeypatch):
    from drillarm_bringup.launcher import LaunchError, RunSpec, run_graph

    scn = write_scenario(tmp_path, duration_s=6.0)
    out = tmp_path / "runs"
    # a SIGKILL of one node needs one process per node (the lockstep default is composed); a grace of
    # GRACE_S: fresh-clone run A's plant had not logged the loss 3 s after the kill (the default grace,
    # 2 s after the 1 s timeout) on a loaded machine, and the launcher stopped it first
    spec = RunSpec(scenario=str(scn), controller=FAULT_CONTROLLER, mode="lockstep", out_dir=out,
                   progress=False, layout="processes", grace_s=GRACE_S)
    plant_log = out / "logs" / spec.bag_name / "plant_node.log"
    killed: dict[str, float] = {}

    def killer():
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            if plant_log.exists() and "sim_time=1.000" in plant_log.read_text():
                time.sleep(0.4)  # ~1.5 s of scenario time at lockstep speed
                ctrl = _controller_child(os.getpid(), 10)
                killed["t"], killed["t_wall"] = time.monotonic(), time.time()
                os.kill(ctrl.pid, signal.SIGKILL)
                return
            time.sleep(0.01)

    with rosgraph.lease_domain() as lease:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        th = threading.Thread(target=killer, daemon=True)
        th.start()
        with pytest.raises(LaunchError, match="controller_node exited with code -9"):
            run_graph(spec)  # in the main thread: it installs signal handlers
        t_end = time.monotonic()
        th.join(5)
    assert "t" in killed, "the controller was never killed"
    bag = out / spec.bag_name
    _check_bag_finalised(bag)
    plant_text = plant_log.read_text()
    assert "controller lost, valves centred (0 A), free run" in plant_text, plant_text[-3000:]
    lost_at = log_time(plant_text, "no command for t = ")   # the plant's loss line
    lost_after_s = None if lost_at is None else round(lost_at - killed["t_wall"], 3)
    figs = _stopping(bag, 0, "lockstep")
    for a, f in figs.items():
        assert f["valve_centred_after_s"] <= 0.002, (a, f)  # centred from the first unanswered sample on
    record_figure("controller_killed_lockstep", "controller_node SIGKILL mid-move (lockstep)",
                  "plant waits lockstep_timeout_s (1 s wall, sim time frozen), then centres the valves "
                  f"and free-runs; run_graph raises LaunchError after the grace period ({GRACE_S:g} s after "
                  "the lockstep timeout); bag finalised",
                  {"axes": figs, "lockstep_timeout_s": LOCKSTEP_TIMEOUT_S,
                   "plant_lost_after_kill_s": lost_after_s,
                   "launcher_done_after_kill_s": round(t_end - killed["t"], 3)})
