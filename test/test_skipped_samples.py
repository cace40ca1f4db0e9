"""Skipped samples: the ESO + MPC controller runs its model over the periods the plant held its last
command (``EsoMpcController.hold``, called by ``AxisSupervisor`` for a gap in the sample times;
SPEC 9.3).

In real time a busy controller answers the newest sample and drops those that came while it worked;
the plant holds the last command over them. A controller whose model steps once per answer then
runs a period behind for every skipped sample. Offline, on the paper scenarios with the shipped set,
with the plant holding the command over the skipped periods:

- with ``hold`` the paper's accuracy holds (MEAE at most the goal of the delay acceptance, no limit
  cycle in the holds: peak-to-peak below twice that goal) with every other sample skipped and with
  30 % skipped at random (runs of up to 4, the regime the realtime tests stop judging at 25 %), and
  MEAE stays within 3x of answering every sample: the model is exact over the held periods, so what
  is left is the lower command rate;
- without it, every other sample skipped leaves the slew axis in a limit cycle (the test can fail);
- the supervisor calls ``hold`` with the gap, bit for bit the same as calling it by hand, and not
  across a reset or a gap longer than ``MAX_HELD_S``; with no gap nothing changes;
- after the controller closed the valve itself (lost measurement), the held command is 0 A.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from drillarm_control.configs import load_config, make_controller
from drillarm_control.delay import DelayParams
from drillarm_control.supervision import max_held_periods
from drillarm_plant.plant import Plant
from drillarm_plant.scenarios import load_scenario
from drillarm_sim.closed_loop import ClosedLoop
from drillarm_sim.simulate import hold_windows

GOAL = {"slew": 5e-5, "pitch": 2e-5}
"""The paper's accuracy (MEAE, rad / m), as in test_delay_acceptance."""
DURATION_S = 20.0
PERIOD_NS = 1_000_000


def _every_other(n: int) -> np.ndarray:
    return np.arange(n) % 2 == 0


def _random_30(n: int) -> np.ndarray:
    """30 % of the samples skipped at random, never more than 4 in a row (seeded)."""
    answered = np.random.default_rng(7).random(n) >= 0.3
    run = 0
    for k in range(n):
        run = 0 if answered[k] else run + 1
        if run > 4:
            answered[k], run = True, 0
    answered[0] = True
    return answered


def _config(delay: int = 0):
    cfg = load_config("pltv_mpc")
    if not delay:
        return cfg
    dp = DelayParams(delay).validate()
    axes = {a: replace(ac, sections={**ac.sections, "delay": dp}) for a, ac in cfg.axes.items()}
    return replace(cfg, axes=axes)


def _run(scenario: str, axis: str, answered: np.ndarray | None, use_hold: bool, delay: int = 0) -> dict:
    """The offline loop (``ClosedLoop``'s order), the controller stepped only at ``answered`` samples;
    between them the plant holds the last command."""
    sc = load_scenario(scenario)
    sp = replace(sc.sensor_params(), delay_periods=delay)
    plant = Plant(None, sc, sensor_params=sp, seed=0, period_s=PERIOD_NS * 1e-9)
    ctrl = make_controller(axis, _config(delay), period_s=PERIOD_NS * 1e-9)
    loop = ClosedLoop(plant, {axis: ctrl})
    n = int(round(DURATION_S / plant.period_s))
    cur = loop.currents
    r, y, last = np.zeros(n), np.zeros(n), 0
    for k in range(n):
        m = plant.measure()[axis]
        loop.refs.begin_step(axis, k * PERIOD_NS, m.position)
        ref = loop.refs[axis].window(k)
        if answered is None or answered[k]:
            if use_hold and k - last > 1:
                ctrl.hold(k - last - 1)
            cur[axis] = ctrl.step(m.position, m.p1, m.p2, ref)
            last = k
        r[k], y[k] = ref[0], plant.truth()[axis]["position"]
        plant.step(cur)
    t = np.arange(n) * plant.period_s

    class _Tr:   # what hold_windows reads
        pass
    tr = _Tr()
    tr.t, tr.r, tr.y = t, r, y
    pp = [float(np.ptp(y[(t >= t0) & (t <= t1)])) for t0, t1 in hold_windows(tr)]
    return {"MEAE": float(np.mean(np.abs(r - y))), "hold_pp": pp}


CASES = [("paper_slew", "slew"), ("paper_pitch", "pitch")]


@pytest.mark.parametrize("scenario, axis", CASES)
@pytest.mark.parametrize("pattern", [_every_other, _random_30], ids=["every_other", "random_30"])
def test_hold_keeps_the_paper_accuracy_when_samples_are_skipped(scenario, axis, pattern):
    n = int(round(DURATION_S * 1e9 / PERIOD_NS))
    fig = _run(scenario, axis, pattern(n), use_hold=True)
    every = _run(scenario, axis, None, use_hold=True)
    assert fig["MEAE"] <= 3.0 * every["MEAE"], (fig, every)
    print(f"\n{scenario} {pattern.__name__}, hold: MEAE {fig['MEAE']:.2e}, "
          f"hold p-p {max(fig['hold_pp']):.1e}")
    assert fig["hold_pp"], fig
    assert max(fig["hold_pp"]) < 2.0 * GOAL[axis], fig
    assert fig["MEAE"] <= GOAL[axis], fig


def test_without_hold_every_other_sample_skipped_leaves_slew_in_a_limit_cycle():
    n = int(round(DURATION_S * 1e9 / PERIOD_NS))
    fig = _run("paper_slew", "slew", _every_other(n), use_hold=False)
    print(f"\npaper_slew every other sample, no hold: MEAE {fig['MEAE']:.2e}, "
          f"hold p-p {max(fig['hold_pp']):.1e}")
    assert max(fig["hold_pp"]) > 2.0 * GOAL["slew"], fig


def test_hold_with_a_delay_compensated_controller():
    """The buffered commands of the delay model (SPEC 4.5) get the held command too: 5 ms of sensor
    delay, compensated, every other sample skipped, stays at the paper's accuracy."""
    n = int(round(DURATION_S * 1e9 / PERIOD_NS))
    fig = _run("paper_slew", "slew", _every_other(n), use_hold=True, delay=5)
    print(f"\npaper_slew 5 ms compensated, every other sample, hold: MEAE {fig['MEAE']:.2e}")
    assert max(fig["hold_pp"]) < 2.0 * GOAL["slew"], fig
    assert fig["MEAE"] <= GOAL["slew"], fig


# --- the supervisor's part ------------------------------------------------------------------------
class _Counting:
    """A real controller that records the hold calls."""

    def __init__(self, ctrl):
        self._c = ctrl
        self.holds: list[int] = []

    def hold(self, periods: int) -> None:
        self.holds.append(periods)
        self._c.hold(periods)

    def __getattr__(self, name):
        return getattr(self._c, name)


class _NoHold:
    """A real controller without ``hold`` for the supervisor (the test holds it by hand)."""

    def __init__(self, ctrl):
        self.inner = ctrl

    def __getattr__(self, name):
        if name == "hold":
            raise AttributeError(name)
        return getattr(self.inner, name)


def _pltv():
    return make_controller("slew", load_config("pltv_mpc"), period_s=PERIOD_NS * 1e-9)


def test_supervisor_holds_over_a_gap_bit_for_bit_as_by_hand():
    from drillarm_control.trajectory import AxisTrajectory, TrajectoryPoint
    from test_supervision import P0, _supervisor, _y0

    top = max_held_periods(PERIOD_NS)
    assert top == 20   # MAX_HELD_S at 1 kHz
    ks = [0, 1, 2, 4, 5, 8, 9, 9 + top + 1, 9 + 2 * top + 3, 9 + 2 * top + 4]   # gaps 1, 2, 20, 21
    runs = {}
    for way in ("supervisor", "by hand"):
        ctrl = _Counting(_pltv()) if way == "supervisor" else _NoHold(_pltv())
        sup = _supervisor(ctrl)
        y0 = _y0(sup)
        us = []
        for i, k in enumerate(ks):
            gap = k - ks[i - 1] - 1 if i else 0
            if way == "by hand" and 0 < gap <= top:
                ctrl.inner.hold(gap)
            us.append(sup.step(k * PERIOD_NS, y0 + 1e-4 * i, P0, P0).u)   # (the axis moves a little)
            if k == 0:   # a move, so that the commands are not all 0 A
                move = AxisTrajectory("slew", None, (TrajectoryPoint(0, y0 + 0.05),))
                assert sup.refs.submit({"slew": move}) == ""
        runs[way] = us
        if way == "supervisor":
            assert ctrl.holds == [1, 2, 20], ctrl.holds   # not the gap longer than MAX_HELD_S
    assert runs["supervisor"] == runs["by hand"]
    assert any(u != 0.0 for u in runs["supervisor"])


def test_no_hold_across_a_reset():
    from test_supervision import P0, _supervisor, _y0

    ctrl = _Counting(_pltv())
    sup = _supervisor(ctrl)
    y0 = _y0(sup)
    sup.step(0, y0, P0, P0)
    sup.step(1 * PERIOD_NS, float("nan"), P0, P0)    # bad input: 0 A, a reset follows
    sup.step(4 * PERIOD_NS, y0, P0, P0)              # the restart: from the measurement, no hold
    sup.step(6 * PERIOD_NS, y0, P0, P0)              # then a gap of 1: held
    assert ctrl.holds == [1]


def test_after_the_controller_closed_the_valve_the_held_command_is_0_A():
    """A lost measurement (more dropouts in a row than max_dropouts): the controller commands 0 A
    and restarts its estimator. A gap after that holds 0 A, not the last command before it: the
    estimate then moves only as the model at 0 A says (9.3-1 with u_j = 0)."""
    from drillarm_control import kernels as K

    ctrl = _pltv()
    y0, p = 0.3, 3.5e6
    ctrl.reset(y0, p, p)
    ref = np.full(ctrl.preview + 1, y0 + 0.05)   # far off: the command grows
    us = [ctrl.step(y0, p, p, ref) for _ in range(30)]
    assert abs(us[-1]) > 0.0
    for _ in range(ctrl.max_dropouts + 1):
        u = ctrl.step(float("nan"), p, p, ref)
    assert u == 0.0
    z0 = ctrl.eso.z.copy()
    m = 5
    ctrl.hold(m)
    # the same m periods by hand at 0 A, from the restarted estimator
    eso = make_controller("slew", load_config("pltv_mpc"), period_s=PERIOD_NS * 1e-9).eso
    eso.reset(float(z0[0]))
    pv = ctrl.model.pv
    for _ in range(m):
        z = eso.skip_correction()
        y = float(z[0])
        w = K.model_xi(pv, y, p, p)
        if ctrl.friction.at_state:
            w += K.friction_accel_term(pv, z[1], z[2])
        eso.predict(K.model_b(pv, y, p, p, 0.0), 0.0, w)
    np.testing.assert_array_equal(ctrl.eso.prior, eso.prior)
