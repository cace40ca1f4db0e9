"""Fault: parameters set at run time to invalid values, in the middle of a lockstep run.

Real graph (plant, controller, recorder processes). While the arm moves, the test sends
invalid SetParameters requests to both nodes (controller: Nc > Np, a negative weight, a
zero rate, a zero observer bandwidth, a string where a number belongs, a negative stale
timeout, a read-only or start-only parameter; plant: watchdog_timeout_s 0 and < 0, a NaN
lockstep timeout, a read-only scenario). Asserted: each is refused with the reason, the
parameters keep their old values, and the run is unaffected: the commands and positions in
the bag equal an offline ``simulate`` of the same scenario bit for bit (a refused set that
had touched the controllers would show), so the node "still controls" exactly as before.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import qos, topics
from drillarm_msgs_py.types import MESSAGE_TYPES
from drillarm_sim.simulate import simulate
from faultkit import FAULT_CONTROLLER, Run, load, record_figure, write_scenario

pytestmark = pytest.mark.timeout(600)

CONTROLLER_BAD = [({"slew.mpc.Nc": 50}, "Nc must be <= Np"),
                  ({"pitch.mpc.Q": -1.0}, "pitch.mpc.Q out of range"),
                  ({"rate_hz": 0.0}, "rate_hz"), ({"slew.eso.w0": 0.0}, "w0"),
                  ({"slew.mpc.Np": "ten"}, "Wrong parameter type"),
                  ({"stale_timeout_s": -1.0}, "stale_timeout_s"),
                  ({"controller": "pid"}, "run time"), ({"axes": ["pitch"]}, "read-only")]
PLANT_BAD = [({"watchdog_timeout_s": 0.0}, "watchdog_timeout_s"),
             ({"watchdog_timeout_s": -1.0}, "watchdog_timeout_s"),
             ({"lockstep_timeout_s": math.nan}, "lockstep_timeout_s"),
             ({"scenario": "paper_pitch"}, "read-only")]


def test_invalid_runtime_parameters_refused_run_unaffected(tmp_path, ros_domain, graph):
    duration = 3.0
    scn = write_scenario(tmp_path, duration_s=duration)
    run = Run(ros_domain, tmp_path, scn, mode="lockstep")
    stamps: list[int] = []
    refused = []
    try:
        run.start_recorder()
        ctrl = run.start_controller()
        # the plant starts once this test subscribes too (3 subscribers): the parameter services
        # are made ready first, so the bad requests land while the arm moves
        plant = run.start_plant(wait_for_subscribers=3, duration_s=duration, lockstep_timeout_s=30.0)
        names = [k for bad, _ in CONTROLLER_BAD for k in bad]
        old_c = graph.get_parameters("/controller_node", names)
        old_p = graph.get_parameters("/plant_node", [k for bad, _ in PLANT_BAD for k in bad])
        for a in ("slew", "pitch"):
            graph.subscribe(topics.sensor(a), MESSAGE_TYPES["sensor"], qos.LOOP,
                            lambda m: stamps.append(cv.stamp_to_ns(m.header.stamp)))
        assert graph.spin_until(lambda: stamps and max(stamps) >= 500_000_000, 180, alive=[plant]), run.logs()
        for node, cases in (("/controller_node", CONTROLLER_BAD), ("/plant_node", PLANT_BAD)):
            for bad, why in cases:
                t_set = max(stamps) * 1e-9
                (res,) = graph.set_parameters(node, bad)
                assert not res.successful and why in res.reason, (node, bad, res.reason)
                refused.append({"node": node, "set": repr(bad), "at_sim_s": round(t_set, 3),
                                "reason": res.reason})
        assert plant.running(), "the run was over before the parameters were set"
        assert graph.get_parameters("/controller_node", names) == old_c
        assert graph.get_parameters("/plant_node", list(old_p)) == old_p
        assert graph.spin_until(lambda: not plant.running(), 300, alive=[ctrl]), run.logs()
        assert plant.returncode == 0 and ctrl.running(), run.logs()
        assert "controller losses 0" in plant.output()
    finally:
        run.stop_all()
    data = load(run.bag())
    ref = simulate(str(scn), FAULT_CONTROLLER, duration_s=duration)
    for a, ax in data.axes.items():
        tr = ref.axes[a]
        assert np.array_equal(ax.u, tr.u), f"{a}: max |du| {np.max(np.abs(ax.u - tr.u))}"
        assert np.array_equal(ax.y, tr.y)
        assert np.ptp(ax.y) > 0.01 * (1 if a == "slew" else 0.1)  # it moved (0.25 rad / 0.06 m)
    record_figure("invalid_runtime_parameters", "invalid parameters set at run time (controller and plant)",
                  "each refused with the reason, old values kept; the run is bit for bit the offline "
                  "simulate",
                  {"refused": len(refused), "cases": refused})
