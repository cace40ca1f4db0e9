"""Plant and controller composed in real time: the in-process link and the paced loop (SPEC 8.3, 9.1).

One realtime run of the real graph (launcher ``run_graph``, layout ``composed_control``: plant and
controller in one process, the recorder in another) on the fault_move scenario with the shipped
tuned controller and ``realtime.busy_wait_s`` set on the plant, so the busy part of the paced
loop runs too. What is asserted holds whatever the scheduler does (SPEC 9.2):

- safety: finite currents within the limit at the valve; no command refused by the plant;
- the link's structure: the controller is handed each sample inside the plant's tick, so every
  sensor sample the plant published after the controller's first command has a command stamped
  with it, and the plant never received a command for a sample it had not published;
- the plant reports its command latency (stamp -> receipt at the plant) and its wake-up lateness
  (the figures are benchmarks, README "The realtime loop", not asserted here);
- the run is bounded: after the move the error stays below ``RUNAWAY_BOUND``.
"""
from __future__ import annotations

import numpy as np
import pytest
import rosgraph
from drillarm_bringup.analysis import load_run
from drillarm_bringup.launcher import RunSpec, run_graph
from drillarm_msgs_py import topics
from drillarm_msgs_py.diagnostics import PLANT_STATUS, plant_axis_status
from faultkit import RUNAWAY_BOUND, U_MAX, last_diag, raw_series, write_scenario

pytestmark = [pytest.mark.timeout(600), pytest.mark.graph, pytest.mark.realtime]

T_MOVE_END = 3.0


def test_composed_realtime_answers_every_sample_inside_the_tick(tmp_path, monkeypatch):
    scn = write_scenario(tmp_path, duration_s=4.0)
    spec = RunSpec(scenario=str(scn), controller="pltv_mpc", mode="realtime", out_dir=tmp_path / "runs",
                   progress=False, layout="composed_control",
                   plant_params={"realtime.busy_wait_s": 0.0003})
    with rosgraph.lease_domain() as lease:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        bag = run_graph(spec)
    run = load_run(bag)
    plant = last_diag(bag, PLANT_STATUS)
    assert "wake_lateness_p99_s" in plant, sorted(plant)
    for a, ax in run.axes.items():
        u = ax.u_applied
        assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= U_MAX + 1e-12, a
        st = last_diag(bag, plant_axis_status(a))
        assert int(st["late_commands"]) == 0 and int(st["stale_commands"]) == 0, (a, st)
        assert int(st["rejected_nonfinite"]) == 0, (a, st)
        assert float(st["command_latency_p99_s"]) > 0.0, (a, st)
        s_stamps, _, _ = raw_series(bag, topics.sensor(a))
        c_stamps, _, _ = raw_series(bag, topics.valve_current(a))
        assert c_stamps.size > 0, a
        answered = set(c_stamps.tolist())
        sensed = set(s_stamps.tolist())
        after_first = {s for s in sensed if s >= c_stamps.min()}
        missing = sorted(after_first - answered)
        assert not missing, f"{a}: {len(missing)} samples without a command, first at {missing[0]} ns"
        assert answered <= sensed, f"{a}: commands for unpublished samples {sorted(answered - sensed)[:5]}"
        e = np.abs(ax.r - ax.y)[ax.t >= T_MOVE_END + 0.2]
        e = e[np.isfinite(e)]
        assert e.size and np.max(e) < RUNAWAY_BOUND[a], (a, float(np.max(e)) if e.size else None)
