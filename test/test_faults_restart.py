"""Fault: controller_node killed mid-move and restarted while the run goes on.

Real graph (plant, controller, recorder processes), fault_move scenario. The controller is
SIGKILLed at peak speed and a new controller_node process is started at once; it comes up
seconds later (imports, JIT warm-up), when the plant has long centred the valve. Asserted:

- bumpless start: the new controller starts from the measured position with u = 0; its first
  command and every step after it change the current by at most du_max = 5 mA per period,
  and so does the current applied at the valve (ground truth) in lockstep; in realtime a
  command that misses its period (the next one replaces it before the plant's tick) makes the
  valve take two steps at once: at most 2 du_max, rarely (reported);
- it tracks the scenario's reference at the plant's current time t_k (realtime: from the
  plant's announced stamp origin), not the scenario from its start, and settles on it.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from drillarm_plant.scenarios import load_scenario
from faultkit import DU_MAX, MID_MOVE_S, Run, load, raw_series, record_figure, write_scenario

pytestmark = pytest.mark.timeout(600)

SETTLE = {"slew": 1e-3, "pitch": 2e-4}
"""Settled: |r - y| below this (rad, m)."""


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_controller_restart_is_bumpless(tmp_path, ros_domain, mode):
    scn = write_scenario(tmp_path, duration_s=9.0)
    sc = load_scenario(scn)
    run = Run(ros_domain, tmp_path, scn, mode=mode)
    try:
        run.start_recorder()
        run.start_controller()
        plant = run.start_plant(lockstep_timeout_s=1.0)
        run.wait_started()
        if mode == "realtime":
            time.sleep(MID_MOVE_S)
        else:
            assert plant.wait_for_output(r"sim_time=1\.000", 120), run.logs()
        run.procs["controller"].kill()
        t_restart = time.time_ns()
        new = run.start_controller(key="controller2")
        assert run.wait_exit("plant", 300) == 0, run.logs()
        assert new.running(), run.logs()
        lost = "controller lost" if mode == "lockstep" else "watchdog centres"
        assert lost in plant.output(), run.logs()
    finally:
        run.stop_all()
    bag = run.bag()
    data = load(bag)
    figs = {}
    for a, ax in data.axes.items():
        st, rc, msgs = raw_series(bag, f"/drillarm/{a}/valve_current")
        u = np.array([m.effort[0] for m in msgs])
        new_cmd = rc > t_restart
        assert new_cmd.any(), f"{a}: no command from the restarted controller"
        u_new = u[new_cmd]
        st_new = st[new_cmd]
        first_k = int(np.searchsorted(ax.stamp_ns, st_new[0]))
        # the valve was centred when the new controller came up, and it starts from 0 A
        assert ax.u_applied[first_k] == 0.0, f"{a}: valve not centred at the restart"
        jumps = np.abs(np.diff(np.concatenate([[0.0], u_new])))
        assert jumps.max() <= DU_MAX + 1e-12, f"{a}: command jump {jumps.max() * 1e3:.3f} mA"
        applied = ax.u_applied[first_k:]
        d_applied = np.abs(np.diff(applied))
        on = np.flatnonzero(applied != 0.0)
        assert on.size and abs(applied[on[0]]) <= DU_MAX + 1e-12, f"{a}: the valve opened with a jump"
        big = int(np.count_nonzero(d_applied > DU_MAX + 1e-12))
        if mode == "lockstep":  # every command is applied for its own period
            assert big == 0, f"{a}: applied current jump {d_applied.max() * 1e3:.3f} mA"
        else:  # real time: a command that misses its period is replaced by the next (two steps at once)
            assert d_applied.max() <= 2 * DU_MAX + 1e-12 and big <= 0.01 * d_applied.size, \
                (a, big, d_applied.max())
        # the reference it tracks is the scenario's at the plant's t_k (not the scenario's start)
        st_r, _, ref_msgs = raw_series(bag, f"/drillarm/{a}/reference")
        r_first = next(m.position[0] for s, m in zip(st_r, ref_msgs, strict=True) if s == st_new[0])
        t_first = float(ax.t[first_k])
        r_expect = float(sc.axes[a].reference(t_first)[0])
        assert r_first == pytest.approx(r_expect, abs=1e-9), (a, t_first, r_first, r_expect)
        e = np.abs(ax.r - ax.y)
        i_settle = next((i for i in range(first_k, e.size) if np.all(e[i:][np.isfinite(e[i:])] < SETTLE[a])),
                        None)
        assert i_settle is not None, f"{a}: never settled after the restart (final |e| {e[-1]:.3g})"
        figs[a] = {"restart_at_s": round(t_first, 3), "offset_at_restart": float(e[first_k]),
                   "first_command_mA": float(u_new[0] * 1e3), "max_command_step_mA": float(jumps.max() * 1e3),
                   "max_applied_step_mA": float(d_applied.max() * 1e3), "applied_steps_over_du_max": big,
                   "peak_current_after_mA": float(np.max(np.abs(u_new)) * 1e3),
                   "settle_time_s": round(float(ax.t[i_settle] - t_first), 3),
                   "final_abs_error": float(e[-1])}
    record_figure(f"controller_restart_{mode}", f"controller_node restarted mid-run ({mode})",
                  "new controller starts from the measured position with u = 0, ramps at <= 5 mA/period "
                  "(bumpless), tracks the reference at the plant's current time",
                  {"axes": figs})
