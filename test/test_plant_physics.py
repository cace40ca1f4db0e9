"""Plant physics (SPEC 2): behaviour checked against independent derivations, not stored numbers.

The expected values are derived here from the SPEC's equations (steady-state balances,
linearised natural frequencies, linkage geometry); none is copied from an earlier run.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from drillarm_description.params import LinkageParams, PlantParams
from drillarm_plant.linkage import joint_angle, stroke
from drillarm_plant.plant import Plant
from drillarm_plant.scenarios import AxisScenario, LoadEvent, Scenario, load_scenario
from scipy.optimize import fsolve

P = PlantParams()
FL, VA, SL, PI = P.fluid, P.valve, P.slew, P.pitch
KQ = VA.c_d * VA.w_v * math.sqrt(2.0 / FL.rho)   # q = KQ x_v sqrt(dp)


def scenario(axis: str, initial: float, load=(), duration: float = 60.0) -> Scenario:
    return Scenario("test", "", duration, {axis: AxisScenario(initial, (), tuple(load))})


def run(plant: Plant, axis: str, currents) -> dict[str, np.ndarray]:
    """Step ``plant`` with the given current sequence; truth after each period as arrays."""
    rows = []
    for u in currents:
        plant.step({axis: float(u)})
        rows.append(plant.truth()[axis])
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def with_substeps(axis: str, n: int) -> PlantParams:
    part = dataclasses.replace(getattr(P, axis), substeps=n)
    return dataclasses.replace(P, **{axis: part})


# --- steady speed -------------------------------------------------------------------------
def stribeck(v, fr):
    return (fr.coulomb + (fr.static - fr.coulomb) * math.exp(-((abs(v) / fr.v_stribeck) ** fr.alpha))) \
        * math.copysign(1.0, v) + fr.viscous * v


def expected_speed(axis: str, i: float) -> float:
    """Steady output speed at constant current ``i`` from the pressure/flow/force balance.

    Steady state means dp_1/dt = dp_2/dt = dv/dt = 0 in SPEC 2.3/2.4, i.e.
      q_1 = A_1 v + C (p_1 - p_2)        (flow into chamber 1 = displacement + leakage)
      q_2 = A_2 v + C (p_1 - p_2)        (flow out of chamber 2)
      A_1 p_1 - A_2 p_2 = B v + F_f(v) + F_L
    with the orifice law q = c_d w_v x_v sqrt(2/rho) sqrt(dp) of SPEC 2.1 (x_v >= 0: dp_1 =
    p_s - p_1, dp_2 = p_2 - p_0; x_v < 0: dp_1 = p_1 - p_0, dp_2 = p_s - p_2, both flows
    negative) and x_v = k_v sgn(i)(|i| - u_dz). Slew: A_1 = A_2 = D_m, B = B_t, no load,
    speed returned at the gear (w_m / n); pitch: A_1, A_2, B = B_c, F_L = F_0.
    Three equations, three unknowns (v, p_1, p_2), solved numerically.
    """
    xv = VA.k_v * math.copysign(abs(i) - VA.u_dz, i)
    g = KQ * xv
    if axis == "slew":
        a1 = a2 = SL.D_m
        c, b, fr, load, scale = SL.C_im, SL.B_t, SL.friction, 0.0, SL.n
    else:
        a1, a2 = PI.A_1, PI.A_2
        c, b, fr, load, scale = PI.C_ic, PI.B_c, PI.friction, PI.F_0, 1.0

    def residual(z):
        v, p1, p2 = z[0], z[1] * 1e6, z[2] * 1e6
        leak = c * (p1 - p2)
        if xv >= 0:
            q1, q2 = g * math.sqrt(max(FL.p_s - p1, 0)), g * math.sqrt(max(p2 - FL.p_0, 0))
        else:
            q1, q2 = g * math.sqrt(max(p1 - FL.p_0, 0)), g * math.sqrt(max(FL.p_s - p2, 0))
        return [(q1 - a1 * v - leak) / (a1 * 1e-3), (q2 - a2 * v - leak) / (a2 * 1e-3),
                (a1 * p1 - a2 * p2 - b * v - stribeck(v, fr) - load) / 1e3]

    v0 = g * math.sqrt(FL.p_s / 2) / a1
    sol, _, ier, msg = fsolve(residual, [v0, 3.5, 3.5], full_output=True, xtol=1e-12)
    assert ier == 1, msg
    return sol[0] / scale


@pytest.mark.parametrize("axis", ["slew", "pitch"])
@pytest.mark.parametrize("i", [0.020, -0.020, 0.008, -0.008])
def test_steady_speed_matches_orifice_flow_balance(axis, i):
    start = {"slew": 1.0, "pitch": 0.01 if i > 0 else 0.17}[axis]
    plant = Plant(None, scenario(axis, start))
    tr = run(plant, axis, [i] * 400)  # 0.4 s: several hydraulic time constants
    v_sim = tr["velocity"][-100:].mean()
    assert np.ptp(tr["velocity"][-100:]) < 0.01 * abs(v_sim), "not steady"
    v_exp = expected_speed(axis, i)
    assert v_sim == pytest.approx(v_exp, rel=0.02)


def test_full_current_speeds_near_spec():
    """SPEC 1 derived checks: about 0.23 rad/s at the gear and 0.14 m/s at the piston."""
    slew = run(Plant(None, scenario("slew", 1.0)), "slew", [VA.u_max] * 400)["velocity"][-1]
    pitch = run(Plant(None, scenario("pitch", 0.01)), "pitch", [VA.u_max] * 400)["velocity"][-1]
    assert slew == pytest.approx(0.23, rel=0.05)
    assert pitch == pytest.approx(0.14, rel=0.05)


# --- dead zone and stiction ------------------------------------------------------------------
@pytest.mark.parametrize("axis,start", [("slew", 1.0), ("pitch", 0.09)])
def test_below_dead_zone_nothing_moves(axis, start):
    plant = Plant(None, scenario(axis, start))
    p0 = plant.truth()[axis]
    u = 0.9 * VA.u_dz
    tr = run(plant, axis, [u, -u] * 250)
    assert np.all(tr["position"] == start) and np.all(tr["velocity"] == 0.0)
    assert np.all(tr["p1"] == p0["p1"]) and np.all(tr["p2"] == p0["p2"])
    # Contrast: just past the dead zone the valve opens and the axis moves.
    moved = run(Plant(None, scenario(axis, start)), axis, [2.0 * VA.u_dz] * 500)
    assert moved["position"][-1] - start > 1e-4


@pytest.mark.parametrize("axis,start", [("slew", 1.0), ("pitch", 0.09)])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_stiction_holds_below_breakaway_and_moves_above(axis, start, sign):
    """At rest, with the valve closed, a load step below the breakaway level F_s leaves the
    axis exactly at rest; slightly above it the axis slides in the direction of the load.
    (Slew: breakaway T_s on the motor shaft = n T_s on the gear shaft, where the load acts.)"""
    fs = SL.friction.static * SL.n if axis == "slew" else PI.friction.static
    results = {}
    for frac in (0.98, 1.05):
        load = (LoadEvent("step", 0.05, sign * frac * fs),)
        # Load sign convention: positive load opposes positive motion.
        tr = run(Plant(None, scenario(axis, start, load)), axis, [0.0] * 500)
        results[frac] = tr
    held = results[0.98]
    assert np.all(held["position"] == start) and np.all(held["velocity"] == 0.0)
    slid = results[1.05]
    assert np.abs(slid["velocity"]).max() > 0.0
    assert -sign * (slid["position"][-1] - start) > 1e-6


def test_valve_drive_breaks_away_when_motor_torque_reaches_breakaway():
    """Slow drive against friction: the slew motor stays put while the valve builds up the
    load pressure, and starts when D_m p_L reaches T_s (sampled at 10 kHz)."""
    plant = Plant(None, scenario("slew", 1.0), period_s=1e-4)
    u = VA.u_dz + 0.1e-3
    moved_at = None
    for _ in range(5000):
        plant.step({"slew": u})
        tr = plant.truth()["slew"]
        p_l = tr["p1"] - tr["p2"]
        if tr["velocity"] != 0.0:
            moved_at = p_l
            break
        assert SL.D_m * p_l <= SL.friction.static * (1 + 1e-9)
    assert moved_at is not None
    assert SL.D_m * moved_at == pytest.approx(SL.friction.static, rel=0.01)


# --- pressures -----------------------------------------------------------------------------
def smooth_profile(axis: str, t: np.ndarray) -> np.ndarray:
    """Scripted open-loop current, A: slow sines well inside +-u_max, crossing zero (stick-slip)."""
    if axis == "slew":
        return 0.008 * np.sin(2 * np.pi * 0.1 * t) + 0.002 * np.sin(2 * np.pi * 1.3 * t)
    return 0.005 * np.sin(2 * np.pi * 0.2 * t) + 0.002 * np.sin(2 * np.pi * 1.7 * t)


OPEN_LOOP_START = {"slew": 1.0, "pitch": 0.05}


def open_loop_scenario(axis: str) -> Scenario:
    """The paper scenario's load profile, starting where the open-loop motion stays clear of the stops."""
    paper = load_scenario(f"paper_{axis}")
    axis_scenario = AxisScenario(OPEN_LOOP_START[axis], (), paper.axes[axis].load)
    return Scenario("open_loop", "", 40.0, {axis: axis_scenario})


@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_pressures_within_physical_bounds(axis):
    """Smooth operation: p_0 <= p <= p_s (orifices cannot fill above supply or drain below tank
    while the valve drives the motion). Full-current reversals every 0.3 s: the inertia being
    stopped compresses one chamber and expands the other, so pressures overshoot by
    compressibility (no relief or anti-cavitation valves are modelled); the bound stated and
    checked is 15 % of p_s beyond [p_0, p_s]."""
    t = np.arange(int(10.0 / 1e-3)) * 1e-3
    tr = run(Plant(None, open_loop_scenario(axis)), axis, smooth_profile(axis, t))
    p = np.concatenate([tr["p1"], tr["p2"]])
    assert FL.p_0 <= p.min() and p.max() <= FL.p_s
    bang = np.where((t[:3000] % 0.6) < 0.3, VA.u_max, -VA.u_max)
    tr = run(Plant(None, scenario(axis, 1.0 if axis == "slew" else 0.09)), axis, bang)
    p = np.concatenate([tr["p1"], tr["p2"]])
    assert np.all(np.isfinite(p))
    assert FL.p_0 - 0.15 * FL.p_s <= p.min() and p.max() <= FL.p_s + 0.15 * FL.p_s


# --- integration accuracy -----------------------------------------------------------------------
@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_halving_substep_changes_40s_open_loop_response_below_1_percent(axis):
    """SPEC 2.7: a 40 s open-loop run (scripted current, paper load profile, stick-slip at the
    current reversals) with the default sub-step and with half of it; the largest position
    difference is < 1 % of the motion's range."""
    t = np.arange(40000) * 1e-3
    u = smooth_profile(axis, t)
    n = getattr(P, axis).substeps
    a = run(Plant(with_substeps(axis, n), open_loop_scenario(axis)), axis, u)["position"]
    b = run(Plant(with_substeps(axis, 2 * n), open_loop_scenario(axis)), axis, u)["position"]
    assert np.ptp(a) > 0.01  # the run really moves
    assert np.abs(a - b).max() < 0.01 * np.ptp(a)


# --- linkage -----------------------------------------------------------------------------------
def test_linkage_angle_matches_geometry_at_both_stroke_ends():
    lk = LinkageParams()
    c = math.sqrt(lk.a ** 2 + lk.b ** 2 - 2 * lk.a * lk.b * math.cos(lk.beta))

    def independent(y):  # included angle opposite the cylinder (length c + y), minus its value at y = 0
        return math.acos((lk.a ** 2 + lk.b ** 2 - (c + y) ** 2) / (2 * lk.a * lk.b)) - lk.beta

    assert joint_angle(0.0) == pytest.approx(0.0, abs=1e-12)
    assert joint_angle(PI.L) == pytest.approx(independent(PI.L), abs=1e-12)
    assert math.degrees(joint_angle(PI.L)) == pytest.approx(44.0, abs=0.5)
    ys = np.linspace(0.0, PI.L, 7)
    assert np.allclose(joint_angle(ys), [independent(y) for y in ys], atol=1e-12)
    assert np.all(np.diff(joint_angle(ys)) > 0)
    assert np.allclose(stroke(joint_angle(ys)), ys, atol=1e-12)


# --- hydraulic natural frequency ------------------------------------------------------------------
def ringing_frequency(axis: str, start: float, u0: float, period: float = 1e-4) -> float:
    """Damped frequency (rad/s) of the velocity ringing after a 1 ms valve pulse.

    The axis is first run at constant current ``u0`` so that it slides: at rest, stiction
    would lock the load and only the oil would be compressed, with no mass oscillation.
    At the chosen speed the Stribeck slope is small against the viscous terms. The velocity
    minus its steady value is sampled at 10 kHz (``period``) and the frequency taken from
    the mean spacing of its first zero crossings.
    """
    plant = Plant(None, scenario(axis, start), period_s=period)
    pre = run(plant, axis, [u0] * int(0.3 / period))["velocity"][-500:]
    v_steady = pre[-1]
    assert v_steady != 0 and np.ptp(pre) < 1e-3 * abs(v_steady), "not sliding steadily before the pulse"
    run(plant, axis, [u0 + 0.004] * int(1e-3 / period))
    s = run(plant, axis, [u0] * int(0.1 / period))["velocity"] - v_steady
    idx = np.where(np.diff(np.sign(s)) != 0)[0]
    tz = (idx + s[idx] / (s[idx] - s[idx + 1])) * period
    assert len(tz) >= 5, "no ringing"
    return math.pi / np.mean(np.diff(tz[:6]))


def test_slew_ringing_frequency_matches_hydraulic_natural_frequency():
    w_h = math.sqrt(4 * FL.beta_e * SL.D_m ** 2 / (SL.V_mt * SL.J_t))      # SPEC 1: ~274 rad/s
    assert ringing_frequency("slew", 0.5, 0.006) == pytest.approx(w_h, rel=0.10)


def test_pitch_ringing_frequency_matches_hydraulic_natural_frequency_at_mid_stroke():
    y = PI.L / 2
    v1, v2 = PI.V_10 + PI.A_1 * y, PI.V_20 + PI.A_2 * (PI.L - y)
    w_h = math.sqrt(FL.beta_e * (PI.A_1 ** 2 / v1 + PI.A_2 ** 2 / v2) / PI.m_c)  # SPEC 1: ~853 rad/s
    # At 6 mA the piston slides steadily at ~37 mm/s (at 4 mA it would stick-slip: the
    # Stribeck slope there is steeper than B_c + k_f); starting 11 mm below mid stroke, the
    # ringing happens at mid stroke.
    assert ringing_frequency("pitch", y - 0.011, 0.006) == pytest.approx(w_h, rel=0.10)


# --- start state, stops --------------------------------------------------------------------------
def test_starts_at_rest_with_equilibrium_pressures_and_stays_there():
    sc = Scenario("t", "", 5.0, {"slew": AxisScenario(0.7, (), (LoadEvent("step", 0.0, 1200.0),)),
                                 "pitch": AxisScenario(0.1, (), (LoadEvent("step", 0.0, 700.0),))})
    plant = Plant(None, sc)
    tr = plant.truth()
    assert tr["slew"]["position"] == 0.7 and tr["pitch"]["position"] == 0.1
    assert tr["slew"]["velocity"] == 0.0 and tr["pitch"]["velocity"] == 0.0
    # Hydraulic force carries the whole load at t = 0 (SPEC 5: F_0 and the load active at t=0).
    assert SL.D_m * (tr["slew"]["p1"] - tr["slew"]["p2"]) == pytest.approx(1200.0 / SL.n, rel=1e-9)
    assert PI.A_1 * tr["pitch"]["p1"] - PI.A_2 * tr["pitch"]["p2"] == pytest.approx(PI.F_0 + 700.0, rel=1e-9)
    # The cylinder's rest state needs no valve flow (p1 = p2, no leakage): zero current keeps it.
    p1 = tr["pitch"]["p1"]
    for _ in range(300):
        plant.step({"slew": 0.0, "pitch": 0.0})
    assert plant.truth()["pitch"]["position"] == 0.1 and plant.truth()["pitch"]["p1"] == p1


def test_end_stop_holds_a_full_current_push():
    plant = Plant(None, scenario("slew", 1.95))
    tr = run(plant, "slew", [VA.u_max] * 1500)
    assert tr["position"].max() < SL.theta_max + 1e-3
    assert abs(tr["velocity"][-1]) < 1e-3
    assert tr["p1"][-1] == pytest.approx(FL.p_s, rel=0.02)  # blocked: chamber 1 fills to supply
    plant = Plant(None, scenario("pitch", 0.01))
    tr = run(plant, "pitch", [-VA.u_max] * 500)
    assert tr["position"].min() > -1e-4 and abs(tr["velocity"][-1]) < 1e-3
