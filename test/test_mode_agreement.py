"""Plant and controller agree on their clock mode, or the controller refuses; the end of a run.

Real nodes over real DDS (plant_node and controller_node as ``ros2 run`` starts them, an
rclpy node in the test process that collects every valve command and the diagnostics):

- the plant announces ``clock_mode``, ``period_s`` and ``stamp_origin_ns`` on /diagnostics;
- a controller whose ``clock_mode`` is not the plant's (both ways) refuses: exit 2, an error
  that names ``clock_mode`` and the value to set, and not one valve command on the graph
  (so nothing computed against the wrong time base reaches the valve: the plant counts 0
  commands);
- a controller whose ``rate_hz`` is not 1/period_s of the plant refuses the same way, naming
  ``rate_hz``;
- a realtime plant exits (0) at the end of its scenario, without ``exit_at_end``, after
  publishing every period's ground truth up to the end (it never stays alive silently);
- a lockstep plant without ``exit_at_end`` stays and says ``ended`` on /diagnostics every second.
"""
from __future__ import annotations

import pytest
import rosgraph
from drillarm_bringup.launcher import scenario_controller_params
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import qos, topics
from drillarm_msgs_py.types import MESSAGE_TYPES

pytestmark = pytest.mark.timeout(600)

DIAG = MESSAGE_TYPES["diagnostics"]


def _plant_status(diag) -> list[dict[str, str]]:
    return [v for _, _, v in rosgraph.diagnostic_statuses(diag, "plant_node")]


@pytest.mark.parametrize("plant_mode, ctrl_mode", [("realtime", "lockstep"), ("lockstep", "realtime")])
def test_controller_in_the_other_mode_refuses_and_sends_nothing(start_node, graph, plant_mode, ctrl_mode):
    cmds = graph.collect(topics.valve_current("slew"), MESSAGE_TYPES["valve_current"], qos.LOOP)
    diag = graph.collect(topics.DIAGNOSTICS, DIAG, qos.DIAGNOSTICS)
    # the plant waits for this subscription, so the test's diagnostics reader is matched before the start
    graph.collect(topics.ground_truth("slew"), MESSAGE_TYPES["ground_truth"], qos.LOOP)
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params("step_slew"), "controller": "pid",
                       "clock_mode": ctrl_mode})
    plant = start_node("drillarm_plant", "plant_node",
                       {"scenario": "step_slew", "clock_mode": plant_mode, "duration_s": 3.0,
                        "exit_at_end": True, "wait_for_truth_subscribers": 1})
    assert graph.spin_until(lambda: not ctrl.running(), 300, alive=[plant]), ctrl.output()
    assert ctrl.returncode == 2, ctrl.output()
    out = ctrl.output()
    assert "refusing to control" in out and f"clock_mode={plant_mode}" in out
    assert f"-p clock_mode:={plant_mode}" in out, out
    assert graph.spin_until(lambda: not plant.running(), 300), plant.output()
    graph.spin_for(0.5)
    assert cmds == [], f"{len(cmds)} valve commands reached the graph from a controller in the wrong mode"
    st = _plant_status(diag)
    assert st and all(v["clock_mode"] == plant_mode and float(v["period_s"]) == 1e-3 for v in st)
    slew = [v for _, _, v in rosgraph.diagnostic_statuses(diag, "plant_node/slew")]
    assert slew and slew[-1]["commands"] == "0"
    # the announcement came before the first sample
    assert st[0]["periods"] == "0"


def test_controller_with_another_rate_refuses(start_node, graph):
    cmds = graph.collect(topics.valve_current("slew"), MESSAGE_TYPES["valve_current"], qos.LOOP)
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params("step_slew"), "controller": "pid",
                       "clock_mode": "realtime",
                       "rate_hz": 500.0})
    plant = start_node("drillarm_plant", "plant_node",
                       {"scenario": "step_slew", "clock_mode": "realtime", "duration_s": 3.0})
    assert graph.spin_until(lambda: not ctrl.running(), 300, alive=[plant]), ctrl.output()
    assert ctrl.returncode == 2 and "-p rate_hz:=1000" in ctrl.output(), ctrl.output()
    assert graph.spin_until(lambda: not plant.running(), 300), plant.output()
    graph.spin_for(0.5)
    assert cmds == []


def test_realtime_plant_exits_at_the_end_after_every_sample(start_node, graph):
    truth = graph.collect(topics.ground_truth("slew"), MESSAGE_TYPES["ground_truth"], qos.LOOP)
    diag = graph.collect(topics.DIAGNOSTICS, DIAG, qos.DIAGNOSTICS)
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params("step_slew"), "controller": "pid",
                       "clock_mode": "realtime"})
    plant = start_node("drillarm_plant", "plant_node",  # exit_at_end left at its default (false)
                       {"scenario": "step_slew", "clock_mode": "realtime", "duration_s": 2.0,
                        "wait_for_truth_subscribers": 1})
    assert graph.spin_until(lambda: not plant.running(), 300, alive=[ctrl]), plant.output()
    assert plant.returncode == 0, plant.output()
    assert "scenario end: 2000 periods" in plant.output()
    # the plant exits once its readers have acknowledged every sample (they are in this process's reader
    # queue then): wait until this process has taken them, however far behind a loaded machine left it
    assert graph.spin_until(lambda: len(truth) >= 2000 and _plant_status(diag)[-1:]
                            and _plant_status(diag)[-1]["mode"] == "ended", 60), len(truth)
    graph.spin_for(0.2)   # (a sample beyond the end would show here)
    # every period up to the end was published (stamps on the 1 ms grid from the origin), then it exited
    st = _plant_status(diag)
    origin = int(st[0]["stamp_origin_ns"])
    stamps = [cv.stamp_to_ns(m.header.stamp) - origin for m in truth]
    # 2000 simulated periods; a starved plant gives lag up (overruns): the origin moves on, a stamp gap
    assert len(stamps) == 2000 and stamps[0] == 0, (len(stamps), stamps[:3])
    steps = {b - a for a, b in zip(stamps, stamps[1:], strict=False)}
    assert all(d > 0 and d % 1_000_000 == 0 for d in steps), sorted(steps)[:5]
    assert st[-1]["mode"] == "ended"


def test_lockstep_plant_without_exit_at_end_says_ended(start_node, graph):
    diag = graph.collect(topics.DIAGNOSTICS, DIAG, qos.DIAGNOSTICS)
    ctrl = start_node("drillarm_control", "controller_node",
                      {**scenario_controller_params("step_slew"), "controller": "pid"})
    plant = start_node("drillarm_plant", "plant_node", {"scenario": "step_slew", "duration_s": 0.3})

    def ended() -> int:
        return sum(1 for v in _plant_status(diag) if v["mode"] == "ended")
    assert graph.spin_until(lambda: ended() >= 3, 300, alive=[plant, ctrl]), plant.output()
    assert plant.running()
    ends = [v for v in _plant_status(diag) if v["mode"] == "ended"]
    assert {v["periods"] for v in ends} == {"300"}
