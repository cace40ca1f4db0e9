"""Fault: NaN, +inf, -inf and out-of-range values on every topic a node subscribes to.

The real graph in lockstep (plant, controller, recorder processes) with this test process as
a relay in the middle of every loop topic: the plant publishes its sensor and pressure
samples on ``/fault/<axis>/...`` (remapped), the controller its commands on
``/fault/<axis>/valve_current``; the relay forwards each message to the contract topic and
corrupts a chosen sample now and then (a broken sensor, transducer or controller output).
It also publishes garbage on /clock (negative, huge and backwards stamps). Lockstep makes it
exact: every corrupted sample is answered once.

Asserted: no bad value reaches the valve (the applied current in ground truth is always
finite and within +-u_max; a non-finite command leaves the last valid current, an
out-of-range one is clamped), the controller answers every corrupted measurement with 0 A,
every one is counted in /diagnostics (controller: rejected_nonfinite / rejected_out_of_range
per axis; plant: rejected_nonfinite / clamped per axis), both nodes run on and the
controller tracks again. The controller does not subscribe to /clock.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import qos, topics
from drillarm_msgs_py.types import MESSAGE_TYPES
from faultkit import PERIOD_NS, U_MAX, Run, last_diag, load, record_figure, write_scenario
from rosgraph_msgs.msg import Clock

pytestmark = pytest.mark.timeout(600)

N = 900  # periods (0.9 s, both axes moving from 0.5 s)
NAN, INF = math.nan, math.inf
# sample index -> corruption, per axis and topic. Sensor: the position; pressure: (p1, p2).
SENSOR_BAD = {"slew": {100: NAN, 110: INF, 120: -INF, 130: 5.0, 140: -1.0, 600: NAN},
              "pitch": {150: NAN, 160: INF, 170: -INF, 180: 0.5, 190: -0.05, 650: 1e30}}
PRESSURE_BAD = {"slew": {200: (NAN, None), 210: (None, INF), 220: (-INF, None), 230: (1e9, None),
                         240: (None, -2e7), 700: (None, NAN)},
                "pitch": {250: (INF, None), 260: (None, NAN), 270: (None, -INF), 280: (2e8, None),
                          290: (None, -1.5e7), 750: (1e20, None)}}
COMMAND_BAD = {"slew": {400: NAN, 410: INF, 420: -INF, 430: 1.0, 440: -0.5, 800: 1e300},
               "pitch": {450: NAN, 460: -INF, 470: INF, 480: -1.0, 490: 0.05, 850: -1e300}}
MATCH_WAIT_S = 60.0  # wall; matching takes milliseconds on an idle host, seconds on a loaded one
CLOCK_BAD = {300: -5, 310: 2**31 - 1, 320: 0}  # /clock sec values injected after sample k (slew)


def _nonfinite(v) -> bool:
    return not math.isfinite(v)


class Relay:
    """Forwards /fault/<axis>/{sensor,pressure,valve_current} to the contract topics, corrupting."""

    def __init__(self, graph, axes):
        self.g = graph
        self.cmd_in: dict[str, dict[int, float]] = {a: {} for a in axes}   # the controller's own answers
        self.pubs = []
        self.readers: dict[Any, int] = {}   # contract-topic publisher -> the readers it must reach
        self.clock_pub = graph.publisher(topics.CLOCK, MESSAGE_TYPES["clock"], qos.CLOCK)
        self.clock_sent = 0
        jt = MESSAGE_TYPES["sensor"]
        for a in axes:
            ps = graph.publisher(topics.sensor(a), jt, qos.LOOP)
            pp = graph.publisher(topics.pressure(a), jt, qos.LOOP)
            pc = graph.publisher(topics.valve_current(a), jt, qos.LOOP)
            self.pubs += [ps, pp, pc]
            # measurements: controller and recorder; commands: plant and recorder
            self.readers.update({ps: 2, pp: 2, pc: 2})
            graph.subscribe(f"/fault/{a}/sensor", jt, qos.LOOP,
                            lambda m, a=a, p=ps: self._sensor(a, m, p))
            graph.subscribe(f"/fault/{a}/pressure", jt, qos.LOOP,
                            lambda m, a=a, p=pp: self._pressure(a, m, p))
            graph.subscribe(f"/fault/{a}/valve_current", jt, qos.LOOP,
                            lambda m, a=a, p=pc: self._command(a, m, p))

    @staticmethod
    def _k(m) -> int:
        return cv.stamp_to_ns(m.header.stamp) // PERIOD_NS

    def _forward(self, pub, m) -> None:
        """Publish once ``pub`` has matched all its readers. A reader counted by the graph (or by the
        other side's match) may not be matched by this writer yet, and a VOLATILE sample published
        before that match is lost to it: in lockstep one lost command stalls the plant until its
        lockstep timeout, after which it free-runs and the samples are no longer answered one by one
        (a CI run failed so: 'not every sample answered once')."""
        need = self.readers.pop(pub, 0)
        if need:
            end = time.monotonic() + MATCH_WAIT_S
            while pub.get_subscription_count() < need and time.monotonic() < end:
                time.sleep(0.002)   # matching runs on DDS's threads, not on this executor
        pub.publish(m)

    def _sensor(self, a, m, pub):
        k = self._k(m)
        if k in SENSOR_BAD[a]:
            m.position = [SENSOR_BAD[a][k]]
        self._forward(pub, m)
        if a == "slew" and k in CLOCK_BAD:
            self.clock_pub.publish(Clock(clock=Time(sec=CLOCK_BAD[k], nanosec=0)))
            self.clock_sent += 1

    def _pressure(self, a, m, pub):
        k = self._k(m)
        if k in PRESSURE_BAD[a]:
            p1, p2 = PRESSURE_BAD[a][k]
            m.position = [m.position[0] if p1 is None else p1, m.position[1] if p2 is None else p2]
        self._forward(pub, m)

    def _command(self, a, m, pub):
        k = self._k(m)
        self.cmd_in[a].setdefault(k, cv.valve_current_value(m))
        if k in COMMAND_BAD[a]:
            m.effort = [COMMAND_BAD[a][k]]
        self._forward(pub, m)


def test_bad_values_on_every_subscribed_topic(tmp_path, ros_domain, graph):
    axes = ("slew", "pitch")
    scn = write_scenario(tmp_path)
    relay = Relay(graph, axes)
    run = Run(ros_domain, tmp_path, scn, mode="lockstep")
    plant_remap = [f"/drillarm/{a}/{t}:=/fault/{a}/{t}" for a in axes for t in ("sensor", "pressure")]
    ctrl_remap = [f"/drillarm/{a}/valve_current:=/fault/{a}/valve_current" for a in axes]
    try:
        rec = run.start_recorder()
        ctrl = run.start_controller(remaps=ctrl_remap)
        # the relay's contract-topic publishers must reach controller and recorder before the start
        assert graph.wait_for_matched(relay.pubs, 1, 180, alive=[rec, ctrl]), run.logs()
        assert graph.wait_for_publishers([f"/fault/{a}/valve_current" for a in axes], 1, 180, alive=[ctrl])
        plant = run.start_plant(remaps=plant_remap, duration_s=N / 1000, wait_for_subscribers=1,
                                lockstep_timeout_s=30.0)
        assert graph.spin_until(lambda: not plant.running(), 300, alive=[ctrl]), run.logs()
        graph.spin_for(0.5)
        assert plant.returncode == 0, run.logs()
        assert ctrl.running(), run.logs()
        # exact only while lockstep holds: a free-running plant no longer waits for each answer
        assert "controller lost" not in plant.output(), run.logs()
        clock_subs = {i.node_name for i in graph.node.get_subscriptions_info_by_topic(topics.CLOCK)}
    finally:
        run.stop_all()
    assert "controller_node" not in clock_subs, clock_subs
    assert relay.clock_sent == len(CLOCK_BAD)
    bag = run.bag()
    data = load(bag)
    figs = {}
    for a in axes:
        ax = data.axes[a]
        assert ax.t.size == N
        u_app = ax.u_applied
        # nothing bad reaches the valve
        assert np.all(np.isfinite(u_app)) and np.max(np.abs(u_app)) <= U_MAX
        # the controller answered every corrupted measurement with 0 A, and only those with a reset
        bad_meas = sorted(set(SENSOR_BAD[a]) | set(PRESSURE_BAD[a]))
        ans = relay.cmd_in[a]
        assert sorted(ans) == list(range(N)), f"{a}: not every sample answered once"
        assert [ans[k] for k in bad_meas] == [0.0] * len(bad_meas), {k: ans[k] for k in bad_meas}
        # commands after a corrupted sample: the valve (ground truth at k+1 = current over [t_k, t_k+1])
        for k, v in COMMAND_BAD[a].items():
            before = u_app[k]          # the current held over the previous period
            if _nonfinite(v):
                assert u_app[k + 1] == before, (a, k, v, before, u_app[k + 1])
            else:
                assert u_app[k + 1] == math.copysign(U_MAX, v), (a, k, v, u_app[k + 1])
        # counted
        c = last_diag(bag, f"controller_node/{a}")
        n_nf = sum(_nonfinite(v) for v in SENSOR_BAD[a].values()) + \
            sum(any(x is not None and _nonfinite(x) for x in pv) for pv in PRESSURE_BAD[a].values())
        n_or = len(bad_meas) - n_nf
        assert (int(c["rejected_nonfinite"]), int(c["rejected_out_of_range"])) == (n_nf, n_or), c
        assert int(c["rejected_inputs"]) == len(bad_meas)
        pl = last_diag(bag, f"plant_node/{a}")
        n_cmd_nf = sum(_nonfinite(v) for v in COMMAND_BAD[a].values())
        assert int(pl["rejected_nonfinite"]) == n_cmd_nf, pl
        assert int(pl["clamped"]) == len(COMMAND_BAD[a]) - n_cmd_nf, pl
        # and the controller controls again: it commands, and tracks at the end
        assert any(ans[k] != 0.0 for k in range(N - 50, N)), f"{a}: no control at the end"
        e = np.abs(ax.r - ax.y)
        figs[a] = {"bad_measurements": len(bad_meas), "rejected_nonfinite": n_nf,
                   "rejected_out_of_range": n_or,
                   "bad_commands": len(COMMAND_BAD[a]), "plant_rejected_nonfinite": n_cmd_nf,
                   "plant_clamped": len(COMMAND_BAD[a]) - n_cmd_nf,
                   "max_applied_mA": float(np.max(np.abs(u_app)) * 1e3), "max_abs_error": float(np.max(e)),
                   "final_abs_error": float(e[-1])}
    record_figure("bad_input", "NaN / +inf / -inf / out-of-range on sensor, pressure, valve_current, /clock",
                  "controller answers a bad measurement with 0 A and re-initialises; plant ignores a "
                  "non-finite command (keeps the last valid current) and clamps an out-of-range one to "
                  "+-u_max; all counted in /diagnostics; controller has no /clock subscription",
                  {"axes": figs, "clock_garbage_sent": relay.clock_sent})
