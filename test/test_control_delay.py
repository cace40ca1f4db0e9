"""Delay in the controller model and the delay-compensating ESO (SPEC 4.5), offline.

Unit level: the delayed ESO is the undelayed one shifted by d periods (same arithmetic), its
forward prediction recovers the present state of a plant that follows the observer's own
model, and d = 0 is a pass-through. Closed loop: with delay 0 the compensated controller
reproduces the default one bit for bit; the acceptance goals of the delay table (README
"Sensor delay") on paper_slew, paper_pitch and bolt_pattern are in test_delay_acceptance.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from drillarm_control.configs import flatten_axis, load_config, make_controller, parse_config
from drillarm_control.delay import (
    MAX_DELAY_PERIODS,
    DelayCompensatedESO,
    DelayParams,
    DriveHistory,
    observer_bandwidth,
)
from drillarm_control.eso import ModelESO
from drillarm_control.model import build_model
from drillarm_sim.simulate import simulate

TS = 1e-3


def _with_delay(name: str, **delay) -> object:
    from dataclasses import replace
    cfg = load_config(name)
    dp = DelayParams(**delay).validate()
    axes = {a: replace(ac, sections={**ac.sections, "delay": dp}) for a, ac in cfg.axes.items()}
    return replace(cfg, axes=axes)


# --- configuration -------------------------------------------------------------------------------
def test_delay_section_defaults_to_no_delay_and_round_trips():
    cfg = load_config("pltv_mpc")
    for a in cfg.axes:
        dp = cfg.axis(a).get("delay")
        assert dp.measurement_periods == dp.command_periods == dp.periods == 0 and dp.compensate
        flat = flatten_axis(cfg, a)
        assert flat[f"{a}.delay.measurement_periods"] == 0 and flat[f"{a}.delay.compensate"] is True


@pytest.mark.parametrize("bad, reason", [
    ({"measurement_periods": -1}, "measurement_periods"),
    ({"measurement_periods": 2.5}, "integer"),
    ({"measurement_periods": True}, "integer"),
    ({"command_periods": -2}, "command_periods"),
    ({"measurement_periods": MAX_DELAY_PERIODS, "command_periods": 1}, "<="),
    ({"compensate": "yes"}, "true/false"),
    ({"stuck_band": -0.1}, "stuck_band"),
    ({"period_ms": 3}, "unknown key"),
])
def test_bad_delay_settings_raise_with_the_reason(bad, reason):
    data = {"kind": "eso_mpc", "slew": {"delay": bad}}
    with pytest.raises(ValueError, match=reason):
        parse_config(data, "bad")


def test_compensation_switch_and_period_count():
    assert DelayParams(5, 1).periods == 6
    assert DelayParams(5, 1, compensate=False).periods == 0
    ctrl = make_controller("slew", _with_delay("pltv_mpc", measurement_periods=4))
    assert isinstance(ctrl.eso, DelayCompensatedESO) and ctrl.eso.n == 4
    off = make_controller("slew", _with_delay("pltv_mpc", measurement_periods=4, compensate=False))
    assert isinstance(off.eso, ModelESO)


def test_drive_history_is_a_ring_of_the_last_n():
    h = DriveHistory(3)
    for v in (1.0, 2.0, 3.0, 4.0):
        h.push(v)
    assert h.ordered().tolist() == [2.0, 3.0, 4.0] and h.oldest() == 2.0 and h.total() == 9.0


# --- the delayed observer --------------------------------------------------------------------------
@pytest.mark.parametrize("d", [1, 5, 20])
def test_delayed_eso_is_the_undelayed_one_d_periods_late(d):
    """Same drives, the delayed ESO gets y_(k-d): its past estimate equals the plain ESO's
    estimate of t_(k-d) exactly (same operations in the same order)."""
    model = build_model("slew")
    plain = ModelESO(model, 100.0, TS)
    late = DelayCompensatedESO(ModelESO(model, 100.0, TS), d)
    n = 400
    rng = np.random.default_rng(1)
    drives = 50.0 * np.sin(np.arange(n) * 2 * math.pi * TS * 1.5) + rng.normal(0.0, 5.0, n)
    y = 0.5 + 0.01 * np.sin(np.arange(n) * 2 * math.pi * TS) + rng.normal(0.0, 1e-6, n)
    plain.reset(y[0])
    late.reset(y[0])
    past = []
    for k in range(n):
        past.append(plain.correct(y[k]).copy())
        plain.predict(1.0, drives[k], 0.0)
        late.correct(y[max(k - d, 0)])
        if k >= d:
            assert np.array_equal(late.delayed, past[k - d]), k
        late.predict(1.0, drives[k], 0.0)


@pytest.mark.parametrize("d, c", [(10, 0), (20, 0), (5, 1)])
def test_prediction_recovers_the_present_state(d, c):
    """A plant that is the observer's model with a constant disturbance: once the observer has
    converged (error ~ exp(-w0 t), 1e-13 after 0.3 s at w0 = 100 rad/s), the prediction over
    d + c periods is the true state at t_(k+c), while the delayed estimate lags by the motion
    over the delay."""
    model = build_model("slew")
    eso = ModelESO(model, 100.0, TS)
    late = DelayCompensatedESO(eso, d, c)
    ad, g = eso.discretisation()
    rng = np.random.default_rng(3)
    n = 1500
    drives = 30.0 * np.sin(np.arange(n) * 2 * math.pi * TS * 2.0) + rng.normal(0.0, 3.0, n)
    z4 = 4.0
    x = np.zeros((n + c + 1, 4))
    x[0] = [0.5, 0.0, 0.0, z4]
    for k in range(n + c):
        # the command of step j acts from t_(j+c): over [t_k, t_k+1] the drive of step k - c
        dk = drives[k - c] if k >= c else 0.0
        x[k + 1] = ad @ x[k] + g * dk
    late.reset(x[0, 0])
    worst_pred, worst_late = 0.0, 0.0
    for k in range(n):
        zp = late.correct(x[max(k - d, 0), 0])
        if k * TS > 0.5:
            worst_pred = max(worst_pred, abs(zp[0] - x[k + c, 0]))
            worst_late = max(worst_late, abs(late.delayed[0] - x[k + c, 0]))
        late.predict(1.0, drives[k], 0.0)
    travel = np.ptp(x[:, 0])
    assert worst_late > 1e-3 * travel                  # the delay is visible without prediction
    assert worst_pred < 1e-6 * travel                  # ... and gone with it


def test_zero_delay_wrapper_is_a_pass_through():
    model = build_model("pitch")
    a = ModelESO(model, 120.0, TS)
    w = DelayCompensatedESO(ModelESO(model, 120.0, TS), 0)
    a.reset(0.05)
    w.reset(0.05)
    for k in range(300):
        y = 0.05 + 1e-3 * math.sin(0.02 * k)
        za, zw = a.correct(y), w.correct(y)
        assert zw is w.eso.z and np.array_equal(za, zw)
        a.predict(2.0e3, 1e-3 * math.cos(0.03 * k), 0.1)
        w.predict(2.0e3, 1e-3 * math.cos(0.03 * k), 0.1)


# --- closed loop: delay 0 is today's controller ----------------------------------------------------
@pytest.mark.parametrize("scenario, duration",
                         [("step_slew", 1.0), ("step_pitch", 1.0), ("bolt_pattern", 6.0)])
def test_delay_zero_is_bit_for_bit_the_default(scenario, duration):
    """Compensation on with d = c = 0 and compensation off: the arrays of the default run exactly
    (bolt_pattern: noisy sensors, off-nominal plant, both axes, holds with the force law)."""
    ref = simulate(scenario, "pltv_mpc", duration_s=duration)
    for cfg in (_with_delay("pltv_mpc", measurement_periods=0),
                _with_delay("pltv_mpc", measurement_periods=7, compensate=False)):
        run = simulate(scenario, cfg, duration_s=duration)
        for a, tr in ref.axes.items():
            o = run.axes[a]
            assert np.array_equal(tr.u, o.u) and np.array_equal(tr.y, o.y)
            assert np.array_equal(tr.z, o.z, equal_nan=True) and np.array_equal(tr.holding, o.holding)


def test_pressure_aware_drives_equal_the_ready_drives_at_constant_pressure():
    """push_command forms b(p) u + xi(p) + w when used (4.5-3); with the pressures constant it is
    the ready-drive path exactly (slew: b depends on the pressures and the sign of u, not on y)."""
    from drillarm_control import kernels as K
    model = build_model("slew")
    p1, p2 = 8.0e6, 5.0e6
    a = DelayCompensatedESO(ModelESO(model, 100.0, TS), 6)
    b = DelayCompensatedESO(ModelESO(model, 100.0, TS), 6)
    a.reset(0.4)
    b.reset(0.4)
    pv = model.pv
    for k in range(200):
        u = 2e-3 * math.sin(0.05 * k)
        y = 0.4 + 1e-3 * math.sin(0.01 * k)
        assert np.array_equal(a.correct_at(y, p1, p2), b.correct(y)), k
        a.push_command(u, 0.3)
        b.predict(K.model_b(pv, y, p1, p2, u), u, K.model_xi(pv, y, p1, p2) + 0.3)


def test_stuck_reset_restarts_the_prediction_from_rest_with_the_buffered_commands():
    """assign_rest: the past ESO takes the rest state; the prediction is redone from it with the
    commands of the window, so a zero window stays exactly at rest and a driven one moves."""
    model = build_model("slew")
    late = DelayCompensatedESO(ModelESO(model, 100.0, TS), 5)
    late.reset(0.3)
    for _ in range(5):
        late.correct(0.3)
        late.predict(1.0, 0.0, 0.0)
    late.correct(0.3)
    late.assign_rest(np.array([0.31, 0.0, 0.0, 0.0]))
    assert np.array_equal(late.z, [0.31, 0.0, 0.0, 0.0]) and late.delayed[0] == 0.31
    for _ in range(5):
        late.predict(1.0, 50.0, 0.0)
        late.correct(0.31)
    late.assign_rest(np.array([0.31, 0.0, 0.0, 0.0]))
    assert late.z[0] > 0.31 and late.z[1] > 0.0          # the window's commands push it forward


def _stuck_window(band: float, drive: float, n: int = 8) -> DelayCompensatedESO:
    """A slew ESO delayed n periods whose window holds n equal ready drives (x3' units), then a
    stuck reset at 0.31 rad with the stuck prediction's band (x3 units)."""
    late = DelayCompensatedESO(ModelESO(build_model("slew"), 100.0, TS), n)
    late.stiction_band = band
    late.reset(0.31)
    for _ in range(n):
        late.correct(0.31)
        late.predict(1.0, 0.0, drive)
    late.correct(0.31)
    late.assign_rest(np.array([0.31, 0.0, 0.0, 0.0]))
    return late


def test_stuck_prediction_keeps_a_stuck_axis_at_rest_inside_the_band_and_frees_it_beyond():
    """4.5-5 (Karnopp in the prediction): from a stuck reset, drives whose built-up acceleration
    stays inside +-band leave the predicted axis exactly where it stuck, at rest (the plain
    prediction moves it: that is what left bolt_pattern's slew stuck short of a hole with 5 ms);
    drives that build more break it loose, with the excess, so it moves less than with no band
    (a stuck axis builds x3 faster than a moving one: motion relieves the pressure, the -a1 x2 term)."""
    n, drive = 8, 2.0                               # x3 after j steps ~ j Ts drive: 0.016 rad/s^2 at most
    plain = _stuck_window(0.0, drive, n)
    assert plain.z[0] > 0.31 and plain.z[1] > 0.0
    held = _stuck_window(1.0, drive, n)             # band far above what the window builds
    assert held.z[0] == 0.31 and held.z[1] == 0.0 and held.z[2] > 0.0
    assert np.array_equal(held.delayed, [0.31, 0.0, 0.0, 0.0])      # the past ESO is untouched by the band
    freed = _stuck_window(0.5 * plain.z[2], drive, n)  # crossed half way through the window
    assert 0.31 < freed.z[0] < plain.z[0] and 0.0 < freed.z[1] < plain.z[1]
    assert 0.0 < freed.z[2] < held.z[2] - 0.25 * plain.z[2]    # it goes on with the excess over the band
    # the band only acts on a stuck reset: the ordinary period's prediction is the plain one
    moving = DelayCompensatedESO(ModelESO(build_model("slew"), 100.0, TS), n)
    moving.stiction_band = 1.0
    moving.reset(0.31)
    for _ in range(n):
        moving.correct(0.31)
        moving.predict(1.0, 0.0, drive)
    ref = DelayCompensatedESO(ModelESO(build_model("slew"), 100.0, TS), n)
    ref.reset(0.31)
    for _ in range(n):
        ref.correct(0.31)
        ref.predict(1.0, 0.0, drive)
    assert np.array_equal(moving.correct(0.31), ref.correct(0.31))


def test_stuck_band_is_a_fraction_of_the_breakaway_force_per_axis():
    """delay.stuck_band: validated 0..1, 0 switches the stuck prediction off; the controller turns it
    into F_s / M in x3 units (the supervisor's F_s and M) only when it predicts over a delay."""
    with pytest.raises(ValueError, match="stuck_band"):
        DelayParams(5, stuck_band=1.5).validate()
    cfg = load_config("pltv_mpc")
    assert cfg.axis("slew").get("delay").stuck_band == 0.5
    assert cfg.axis("pitch").get("delay").stuck_band == 0.25
    for axis in ("slew", "pitch"):
        c = make_controller(axis, _with_delay("pltv_mpc", measurement_periods=5, stuck_band=0.5))
        sup = c.supervisor
        assert sup.stiction > 0
        assert c.eso.stiction_band == pytest.approx(0.5 * sup.stiction / sup.mass, rel=1e-15)
        off = make_controller(axis, _with_delay("pltv_mpc", measurement_periods=5, stuck_band=0.0))
        assert off.eso.stiction_band == 0.0


def test_observer_bandwidth_is_capped_by_the_delay_window():
    """4.5-6: w0 (d + c) Ts <= w0_delay_product. The shipped w0 = 100 rad/s is untouched up to 10
    periods (so every result up to 10 ms stays what it was, bit for bit) and halved at 20; 0 or no
    delay leaves w0 alone; the controller's ESO gets the capped value."""
    assert observer_bandwidth(100.0, DelayParams(10).validate(), TS) == 100.0
    assert observer_bandwidth(100.0, DelayParams(20).validate(), TS) == pytest.approx(50.0, rel=1e-12)
    assert observer_bandwidth(100.0, DelayParams(15, 5).validate(), TS) == pytest.approx(50.0, rel=1e-12)
    assert observer_bandwidth(100.0, DelayParams(20, w0_delay_product=0.0).validate(), TS) == 100.0
    assert observer_bandwidth(100.0, DelayParams(20, compensate=False).validate(), TS) == 100.0
    assert observer_bandwidth(100.0, DelayParams(0).validate(), TS) == 100.0
    with pytest.raises(ValueError, match="w0_delay_product"):
        DelayParams(5, w0_delay_product=-1.0).validate()
    for d, w0 in ((0, 100.0), (10, 100.0), (20, 50.0)):
        c = make_controller("slew", _with_delay("pltv_mpc", measurement_periods=d))
        base = c.eso.eso if d else c.eso
        assert base.w0 == pytest.approx(w0, rel=1e-12), d


def test_with_a_delay_the_hold_nudges_only_offsets_a_slip_can_reduce():
    """4.5-7: a slip runs n Ts unseen and covers up to s = (F_s - F_c) / (2 M) (n Ts)^2 (Stribeck excess
    over the supervisor's M), so the nudge threshold is max(nudge_tol, s / 2); nothing changes without
    a delay, and nudge_tol = 0 (no nudging) stays 0."""
    from dataclasses import replace

    from drillarm_control import kernels as K
    from drillarm_control.standstill import SupervisorSetting
    for axis in ("slew", "pitch"):
        plain = make_controller(axis, _with_delay("pltv_mpc", measurement_periods=0))
        tol = plain.sp.nudge_tol
        assert plain.supervisor.settings[SupervisorSetting.NUDGE_TOL] == tol > 0
        for d in (2, 5, 10):
            c = make_controller(axis, _with_delay("pltv_mpc", measurement_periods=d))
            pv, sup = c.model.pv, c.supervisor
            s = (pv[K.ModelSlot.F_S] - pv[K.ModelSlot.F_C]) / (2.0 * sup.mass) * (d * TS) ** 2
            assert sup.settings[SupervisorSetting.NUDGE_TOL] == pytest.approx(max(tol, s / 2), rel=1e-12)
        cfg = _with_delay("pltv_mpc", measurement_periods=5)
        ac = cfg.axes[axis]
        st = replace(ac.get("standstill"), nudge_tol=0.0).validate()
        cfg = replace(cfg, axes={**cfg.axes, axis: replace(ac, sections={**ac.sections, "standstill": st})})
        assert make_controller(axis, cfg).supervisor.settings[SupervisorSetting.NUDGE_TOL] == 0.0
    # the pitch at 5 ms: beyond its hold window, so it does not nudge at all
    c = make_controller("pitch", _with_delay("pltv_mpc", measurement_periods=5))
    assert c.supervisor.settings[SupervisorSetting.NUDGE_TOL] > c.sp.window


def test_hold_entry_uses_the_velocity_of_the_sample_instant():
    """With a delay the stuck test sees samples up to t_(k-d), so the hold-entry velocity test takes
    the velocity estimated for t_(k-d), not the prediction to t_k (which knows no stiction beyond the
    band and moves a stuck axis the valve keeps pushing; bolt_pattern's pitch never re-entered its
    hold with 5 ms). A stuck axis under a steady push enters the hold; the same with the predicted
    velocity would not."""
    from dataclasses import replace
    cfg = _with_delay("pltv_mpc", measurement_periods=5, stuck_band=0.0)
    ac = cfg.axes["pitch"]
    # an entry velocity bound of 0.1 mm/s: below what the prediction shows here (~0.3 mm/s), far above
    # the zero the stuck reset gives the sample instant
    st = replace(ac.get("standstill"), velocity=1.0e-4).validate()
    cfg = replace(cfg, axes={**cfg.axes, "pitch": replace(ac, sections={**ac.sections, "standstill": st})})
    c = make_controller("pitch", cfg)
    y, p1, p2 = 0.05, 9.0e6, 4.0e6
    c.reset(y, p1, p2)
    ref = np.full(c.preview + 1, y + 1.0e-5)          # 10 um off a still reference: inside the window
    held = False
    v_pred = []
    for _ in range(200):
        c.step(y, p1, p2, ref)
        v_pred.append(abs(float(c.eso.z[1])))
        held = held or c.supervisor.holding
    assert held, "a stuck axis inside the window must enter the hold"
    assert max(v_pred) > c.sp.velocity, "the test needs a prediction that moves (else it cannot fail)"


def test_prediction_on_the_pitch_grid_takes_each_step_at_its_own_stroke():
    """Pitch: a1 depends on the stroke, so every period of the forward prediction (4.5-2) uses the
    Ad, G of the cell its propagated state is in. Checked against the same propagation written out
    here with numpy and ModelESO's own lookup, over a window that crosses many 1 mm cells; then a
    non-finite estimate comes out as NaN (the step's finite check closes the valve), not a fault."""
    from drillarm_control import kernels as K
    model = build_model("pitch")
    eso = ModelESO(model, 120.0, TS)
    d, c = 12, 2
    late = DelayCompensatedESO(eso, d, c)
    late.reset(0.02)
    pv, p1, p2 = model.pv, 9.0e6, 4.0e6
    us, ws = [], []
    cells = set()
    for k in range(400):
        y = 0.02 + 0.03 * (1.0 - math.cos(0.01 * k))          # 0.02 .. 0.08 m: tens of cells
        z = late.correct_at(y, p1, p2)
        if k == 0:     # before the first push_command the buffer holds ready drives (0), not commands
            late.push_command(0.0, 0.1)
            us.append(0.0)
            ws.append(0.1)
            continue
        # the same prediction by hand: the past ESO's update with the oldest drive, then the others
        n = d + c
        u_win = (([0.0] * n) + us)[-n:]
        w_win = (([0.0] * n) + ws)[-n:]
        zp = eso.prior                                      # already advanced by correct_at
        x = zp.copy()
        for j in range(1, n):
            kk = eso._index(x[0])
            cells.add(kk)
            drive = K.model_b(pv, x[0], p1, p2, u_win[j]) * u_win[j] + K.model_xi(pv, x[0], p1, p2) + w_win[j]
            x = eso._ad[kk] @ x + eso._g[kk] * drive
        assert np.allclose(z, x, rtol=1e-12, atol=1e-15), k
        u = 2e-3 * math.sin(0.02 * k)
        us.append(u)
        ws.append(0.1)
        late.push_command(u, 0.1)
    assert len(cells) > 20
    late.eso._zp[0] = math.nan                              # a broken prior
    assert np.isnan(late.correct_at(0.05, p1, p2)[0])
