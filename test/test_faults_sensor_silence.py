"""Fault: one axis's position sensor silent for 200 ms (realtime), through the real graph.

plant_node's fault-injection hook ``fault.sensor_silence.*`` (off by default) suppresses the
slew sensor topic for plant times [1.0, 1.2) s while the arm moves; pressures, ground truth and
the pitch axis go on. Asserted: the controller commands 0 A once its stale timeout has passed
(ERROR "stale sensor" in /diagnostics), nothing but 0 A reaches the slew valve until the
samples return, then it re-initialises from the measurement and tracks again (back below
``RUNAWAY_BOUND``, a tenth of the move); pitch is not disturbed (no ERROR, its error stays below its
``RUNAWAY_BOUND``). How close each axis tracks on the wall clock of a loaded machine is reported.
"""
from __future__ import annotations

import numpy as np
import pytest
from faultkit import (
    RUNAWAY_BOUND,
    Run,
    diag_values,
    last_diag,
    load,
    raw_series,
    realtime_shortfall,
    record_figure,
    write_scenario,
)

pytestmark = pytest.mark.timeout(600)

T0, DUR = 1.0, 0.2
STALE_S = 0.05      # controller default stale_timeout_s
ERROR = 2


def test_sensor_silent_200ms_realtime(tmp_path, ros_domain):
    scn = write_scenario(tmp_path, duration_s=4.0)
    run = Run(ros_domain, tmp_path, scn, mode="realtime")
    try:
        run.start_recorder()
        run.start_controller()
        plant = run.start_plant(**{"fault.sensor_silence.axis": "slew", "fault.sensor_silence.start_s": T0,
                                   "fault.sensor_silence.duration_s": DUR})
        assert run.wait_exit("plant", 300) == 0, run.logs()
        assert "FAULT INJECTION on: slew position sensor silent" in plant.output()
    finally:
        run.stop_all()
    ctrl_log = run.procs["controller"].output()   # (after its exit: the whole log)
    bag = run.bag()
    data = load(bag)
    shortfall = realtime_shortfall(bag, data.axes)  # '' when the machine ran the loop in real time
    slew = data.axes["slew"]
    t = slew.t
    # the plant really left those samples out, and only those
    st_s, _, _ = raw_series(bag, "/drillarm/slew/sensor")
    ts = (st_s - slew.stamp_ns[0]) * 1e-9
    assert not np.any((ts >= T0 - 1e-9) & (ts < T0 + DUR - 1e-9))
    assert int(last_diag(bag, "plant_node/slew")["silenced_samples"]) == round(DUR * 1000)
    win = (t >= T0) & (t < T0 + DUR)
    u = slew.u_applied
    # the valve: 0 A from (about) the stale timeout until the samples return, never anything else
    i0 = int(np.searchsorted(t, T0))
    zero = np.flatnonzero(u[i0:] == 0.0)
    assert zero.size, "the valve was never centred during the silence"
    i_zero = i0 + int(zero[0])
    t_zero = float(t[i_zero] - T0)
    i_back = int(np.searchsorted(t, T0 + DUR))
    assert t_zero < DUR, f"valve centred only {t_zero:.3f} s after the silence began"
    assert np.all(u[i_zero:i_back + 1] == 0.0), "current applied during the silence after the stale timeout"
    # what the controller said: ERROR stale sensor during, OK again after, one stale event
    st = diag_values(bag, "controller_node/slew")
    assert any(lv == ERROR and "stale sensor" in msg for lv, msg, _, _ in st)
    # OK again once the samples are back (until the plant ends: then every input goes stale)
    _, gt_rc, _ = raw_series(bag, "/drillarm/slew/ground_truth")
    i_ok = int(np.searchsorted(slew.stamp_ns, slew.stamp_ns[0] + int((T0 + DUR + 0.2) * 1e9)))
    t_back_ns = int(gt_rc[i_ok])
    after = [x for x in st if t_back_ns <= x[3] <= int(gt_rc[-1])]
    if not shortfall:  # (a controller that keeps missing deadlines can go stale again)
        assert after and all(lv < ERROR for lv, _, _, _ in after), [(lv, m) for lv, m, _, _ in after]
        assert after[-1][2]["stale_events"] == "1", after[-1][2]
    assert "data good again, controller re-initialised" in ctrl_log
    # recovery: non-zero current again soon after the samples return, tracking error back down
    nz = np.flatnonzero(u[i_back:] != 0.0)
    assert nz.size, "the slew valve never opened again"
    t_recover = float(t[i_back + int(nz[0])] - (T0 + DUR))
    e = np.abs(slew.r - slew.y)
    drift = float(np.max(np.abs(slew.y[win] - slew.y[i0])))
    back = np.flatnonzero(e[i_back:] < RUNAWAY_BOUND["slew"])
    if not shortfall:
        assert back.size, f"slew never back on the reference after the silence (final |e| {e[-1]:.3g} rad)"
        assert np.nanmax(e[-300:]) < RUNAWAY_BOUND["slew"], "slew not recovered at the end"
    near = np.flatnonzero(e[i_back:] < 1e-3)
    t_on_ref = float(t[i_back + int(near[0])] - (T0 + DUR)) if near.size else None
    # pitch: never an ERROR, tracking as usual
    pitch = data.axes["pitch"]
    pitch_errors = [msg for lv, msg, _, t_rc in diag_values(bag, "controller_node/pitch")
                    if t_rc <= gt_rc[-1] and lv == ERROR]
    # (a machine that could not run the loop stalls the process past the 50 ms stale timeout on
    # pitch too: those ERRORs are reported with the shortfall, like slew's "OK again" checks above)
    if not shortfall:
        assert not pitch_errors, pitch_errors[:5]
    e_pitch = np.abs(pitch.r - pitch.y)
    if not shortfall:
        assert np.nanmax(e_pitch) < RUNAWAY_BOUND["pitch"]  # tracking (how well: reported)
    e_after = e[i_back:]
    record_figure("sensor_silence_200ms", "slew position sensor silent 200 ms (realtime, mid-move)",
                  "controller holds the last command, then after its 50 ms stale timeout commands 0 A "
                  "(ERROR stale sensor); re-initialises and tracks when samples return; pitch undisturbed",
                  {"valve_centred_after_s": round(t_zero, 4), "stale_timeout_s": STALE_S,
                   "drift_during_silence_rad": drift, "valve_reopened_after_return_s": round(t_recover, 4),
                   "max_abs_error_after_return_rad": float(np.nanmax(e_after)),
                   "back_within_1mrad_after_s": None if t_on_ref is None else round(t_on_ref, 4),
                   "pitch_max_abs_error_m": float(np.nanmax(e_pitch)), "realtime_shortfall": shortfall,
                   "pitch_error_statuses": len(pitch_errors),
                   "max_abs_error_before_rad": float(np.nanmax(e[:i0])), "final_abs_error_rad": float(e[-1])})
    if shortfall:
        pytest.skip(shortfall)
