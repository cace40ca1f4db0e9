"""Unit tests of the controller core (drillarm_control) against simple, known models.

Behaviour and physics, not copied numbers: eigenvalues against their definition, the
model against the SPEC's derived checks, constraints against their limits.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from drillarm_control import kernels as K
from drillarm_control.adrc import ADRCParams, fhan
from drillarm_control.configs import (
    config_from_parameters,
    flatten_axis,
    list_configs,
    load_config,
    make_controller,
    parse_config,
)
from drillarm_control.deadzone import DeadZoneCompensator
from drillarm_control.eso import IntegratorESO, ModelESO
from drillarm_control.ltv_mpc import LTVMPC, MPCParams
from drillarm_control.model import build_model, equilibrium_pressures
from drillarm_control.pid import PIDController, PIDParams
from drillarm_control.qp_backends import OsqpBackend
from drillarm_description.params import PlantParams

TS = 1e-3


# --- model (SPEC 1 derived checks, SPEC 3) ---------------------------------------------------
def test_slew_model_hydraulic_frequency_and_full_speed():
    m = build_model("slew")
    p = PlantParams()
    s = p.slew
    w_h = math.sqrt(4 * p.fluid.beta_e * s.D_m ** 2 / (s.V_mt * s.J_t))
    # a1 = (D_m^2 + C_im B_t)/(J_t V) is w_h^2 up to the tiny leakage-damping product
    assert m.a1() == pytest.approx(w_h ** 2, rel=1e-3)
    assert math.sqrt(m.a1()) == pytest.approx(274.0, abs=1.0)
    p1, p2 = equilibrium_pressures("slew")
    v_full = m.velocity_gain(1.0, p1, p2, 1.0) * (p.valve.u_max - p.valve.u_dz)
    assert 0.2 < v_full < 0.27          # SPEC 1: "about 0.23 rad/s at the gear"


def test_pitch_model_hydraulic_frequency_and_full_speed():
    m = build_model("pitch")
    p = PlantParams()
    y = p.pitch.L / 2
    assert math.sqrt(m.a1(y)) == pytest.approx(853.0, rel=0.01)
    p1, p2 = equilibrium_pressures("pitch")
    # equilibrium pressures balance the static load
    assert p.pitch.A_1 * p1 - p.pitch.A_2 * p2 == pytest.approx(p.pitch.F_0, rel=1e-9)
    v_full = m.velocity_gain(y, p1, p2, 1.0) * (p.valve.u_max - p.valve.u_dz)
    assert 0.12 < v_full < 0.16         # SPEC 1: "about 0.14 m/s"
    # sgn(u) selects the orifice pair: retracting against F_0 has a different gain
    assert m.b(y, p1, p2, 1.0) != m.b(y, p1, p2, -1.0)


def test_friction_derivative_is_regularised_and_consistent():
    m = build_model("pitch")
    pv = m.pv
    for v in (-0.05, -1e-3, 0.0, 2e-4, 0.02):
        h = 1e-8
        num = (K.friction_value(pv, v + h) - K.friction_value(pv, v - h)) / (2 * h)
        assert K.friction_slope(pv, v) == pytest.approx(num, rel=1e-4, abs=1e-3)
    # bounded at zero speed: T_s / eps + k_f
    fr = PlantParams().pitch.friction
    assert K.friction_slope(pv, 0.0) == pytest.approx(fr.static / pv[K.ModelSlot.F_EPS] + fr.viscous)
    # far from zero it is the Stribeck law
    v = 0.05
    stribeck = fr.coulomb + (fr.static - fr.coulomb) * math.exp(-v / fr.v_stribeck) + fr.viscous * v
    assert K.friction_value(pv, v) == pytest.approx(stribeck, rel=1e-6)


# --- numerics --------------------------------------------------------------------------------
def test_numba_expm_and_zoh_match_scipy():
    rng = np.random.default_rng(1)
    for scale in (1e-3, 0.3, 3.0):
        a = rng.normal(size=(5, 5)) * scale
        assert np.allclose(K.expm(a), scipy.linalg.expm(a), rtol=1e-12, atol=1e-14)
    m = build_model("pitch")
    ac = np.array([[0, 1, 0], [0, 0, 1], [0, -m.a1(0.09), -m.a2()]], dtype=float)
    bc = np.array([[0.0], [0.0], [5e6]])
    ad, bd = K.zoh(ac, bc, TS)
    big = np.zeros((4, 4))
    big[:3, :3], big[:3, 3:] = ac * TS, bc * TS
    e = scipy.linalg.expm(big)
    assert np.allclose(ad, e[:3, :3], rtol=1e-11, atol=1e-15)
    assert np.allclose(bd, e[:3, 3:], rtol=1e-11, atol=1e-15)


def test_block_zoh_equals_expm_of_the_augmented_matrix_bit_for_bit():
    """zoh works on the blocks of [A B; 0 0] (a third of the products); it must give exactly what
    expm of the whole augmented matrix gives, since the MPC's published figures were computed with
    that, and offline and lockstep share the code either way."""
    rng = np.random.default_rng(7)
    cases = []
    for axis in ("slew", "pitch"):
        m = build_model(axis)
        for _ in range(50):
            ac = np.zeros((3, 3))
            ac[0, 1] = ac[1, 2] = 1.0
            # the linearised axes' range: -a1 up to ~1e6 1/s^2, -a2 up to ~1e3 1/s, b up to ~1e6
            ac[2] = -np.abs(rng.normal(size=3)) * 10.0 ** rng.uniform(-1, 6, size=3)
            ac[2, rng.integers(0, 3)] = 0.0           # exact zeros exercise the skipped products
            bc = np.zeros((3, 2))
            bc[2, 0] = 10.0 ** rng.uniform(2, 6) * rng.choice((-1.0, 1.0))
            bc[2, 1] = 1.0
            cases.append((ac, bc))
        cases.append((np.array([[0, 1, 0], [0, 0, 1], [0, -m.a1(m.y_min), -m.a2()]], dtype=float),
                      np.array([[0.0, 0.0], [-0.0, 0.0], [5e6, 1.0]])))
    for ac, bc in cases:
        ad, bd = K.zoh(ac, bc, TS)
        big = np.zeros((5, 5))
        big[:3, :3], big[:3, 3:] = ac * TS, bc * TS
        e = K.expm(big)
        assert np.all(np.isfinite(e)), (ac, bc)
        assert np.array_equal(ad, e[:3, :3]) and np.array_equal(bd, e[:3, 3:]), (ac, bc)
        assert np.array_equal(np.signbit(ad), np.signbit(e[:3, :3]))


# --- ESO (SPEC 4.1) ---------------------------------------------------------------------------
def test_eso_tables_are_shared_by_their_inputs_and_owned_by_each_eso():
    """The observer tables are cached by what they are computed from (a PSO run builds the same
    pitch ESO every evaluation): a cached build equals a fresh one exactly, every ESO owns writeable
    copies, and a different bandwidth gives different tables."""
    from drillarm_control import eso as eso_mod
    model = build_model("pitch")
    eso_mod._TABLES.clear()
    fresh = ModelESO(model, 100.0, TS)
    cached = ModelESO(model, 100.0, TS)
    assert len(eso_mod._TABLES) == 1
    for name in ("_ad", "_g", "_lp", "_lc"):
        a, b = getattr(fresh, name), getattr(cached, name)
        assert np.array_equal(a, b) and a is not b and not np.shares_memory(a, b)
        assert a.flags.writeable and b.flags.writeable
    other = ModelESO(model, 150.0, TS)
    assert len(eso_mod._TABLES) == 2 and not np.array_equal(other._lc, fresh._lc)
    fresh._lc[0, 0] += 1.0                      # one ESO's arrays are not another's
    assert not np.array_equal(fresh._lc, ModelESO(model, 100.0, TS)._lc)


@pytest.mark.parametrize("axis", ["slew", "pitch"])
@pytest.mark.parametrize("w0", [30.0, 100.0, 400.0])
def test_eso_discrete_error_poles_at_exp_minus_w0_ts(axis, w0):
    eso = ModelESO(build_model(axis), w0, TS)
    for y in ((1.0,) if axis == "slew" else (0.01, 0.09, 0.17)):
        m = eso.error_matrix(y)
        target = np.poly(np.full(4, math.exp(-w0 * TS)))
        assert np.allclose(np.poly(m), target, rtol=0, atol=1e-10)
        # a 4-fold defective eigenvalue is numerically spread by ~eps^(1/4)
        assert np.max(np.abs(np.linalg.eigvals(m) - math.exp(-w0 * TS))) < 1e-3


def test_paper_binomial_gains_on_the_model_leave_a_slow_pole():
    """SPEC 4.1 Note: [4w0, 6w0^2, 4w0^3, w0^4] on the model put a pole near -0.09 rad/s."""
    m = build_model("slew")
    w0 = 30.0
    a = np.zeros((4, 4))
    a[0, 1] = a[1, 2] = a[2, 3] = 1.0
    a[2, 1], a[2, 2] = -m.a1(), -m.a2()
    lg = np.array([4 * w0, 6 * w0 ** 2, 4 * w0 ** 3, w0 ** 4])
    ev = np.linalg.eigvals(a - np.outer(lg, [1, 0, 0, 0]))
    slowest = np.min(np.abs(ev.real))
    assert slowest < 1.0                    # seconds-long disturbance convergence
    eso = ModelESO(m, w0, TS)               # ours: all at exp(-w0 Ts)
    assert np.max(np.abs(np.linalg.eigvals(eso.error_matrix()))) < math.exp(-0.9 * w0 * TS)


def test_eso_tracks_states_and_constant_disturbance_of_its_model():
    """Simulate the ESO's own (exactly discretised) model with an unknown constant d."""
    model = build_model("slew")
    eso = ModelESO(model, 100.0, TS)
    ad, g = eso.discretisation()
    b, d = model.b(1.0, 3.5e6, 3.5e6, 0.0), -150.0
    x = np.array([0.5, 0.0, 0.0, d])
    eso.reset(0.5)
    for k in range(600):
        u = 2e-4 * math.sin(2 * math.pi * 2 * k * TS)
        eso.correct(x[0])
        eso.predict(b, u, 0.0)
        x = ad @ x + g * (b * u)
    eso.correct(x[0])
    assert eso.z[3] == pytest.approx(d, rel=1e-3)
    assert np.allclose(eso.z[:3], x[:3], rtol=1e-3, atol=1e-7)


def test_integrator_eso_binomial_poles():
    e = IntegratorESO(30.0, 80.0, TS)
    assert np.allclose(e.gains, [120.0, 5400.0, 108000.0, 810000.0])
    assert np.allclose(np.poly(e.phi), np.poly(np.full(4, math.exp(-30 * TS))), atol=1e-10)


# --- LTV-MPC (SPEC 4.2) ----------------------------------------------------------------------
def _mpc_loop(params: MPCParams, n: int, target: float, max_iter_fail: bool = False, cls=LTVMPC):
    """Closed loop of the MPC on the exact discretised slew model with perfect state."""
    model = build_model("slew")
    mpc = cls(model, params, TS)
    p1 = p2 = 3.5e6
    x = np.array([0.5, 0.0, 0.0])
    u = 0.0
    us, ys = [], []
    w = np.zeros(params.Np)
    ref = np.full(params.Np + 1, target)
    for _ in range(n):
        du = mpc.solve(x, 0.0, u, p1, p2, w, ref)
        u += du
        us.append(u)
        x = K.rk4_step(model.pv, x, u, p1, p2, 0.0, False, TS, 8)
        ys.append(x[0])
    return mpc, np.array(us), np.array(ys)


def test_mpc_tracks_a_step_within_current_and_rate_limits():
    p = MPCParams(u_max=0.019, du_max=0.005)
    mpc, us, ys = _mpc_loop(p, 1500, 0.52)
    assert np.all(np.abs(us) <= p.u_max * (1 + 1e-9))
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], us]))) <= p.du_max * (1 + 1e-9))
    assert abs(ys[-1] - 0.52) < 1e-5
    assert mpc.fallbacks <= 0.01 * us.size          # a rare non-converged QP falls back
    assert mpc.last_info["qp_status"] == "solved"


def test_mpc_large_step_saturates_but_never_exceeds_limits():
    p = MPCParams(u_max=0.019, du_max=0.005)
    _, us, ys = _mpc_loop(p, 600, 0.8)
    assert np.max(np.abs(us)) == pytest.approx(p.u_max, rel=1e-6)   # the limit is used ...
    assert np.all(np.abs(us) <= p.u_max * (1 + 1e-9))               # ... never exceeded
    assert ys[-1] > 0.5


def test_mpc_failed_solve_falls_back_and_is_counted():
    p = MPCParams(max_iter=1, solver="osqp")          # OSQP cannot converge in one iteration
    mpc, us, _ = _mpc_loop(p, 20, 0.6)
    assert mpc.fallbacks == 20
    assert np.all(np.isfinite(us))
    assert mpc.last_info["fallback"] in ("shifted_plan", "hold")


def test_mpc_osqp_extension_shortcut_solves_the_same_qp():
    """The direct calls into the osqp extension (speed) give the wrapper's numbers bit for bit."""
    p = MPCParams(u_max=0.019, du_max=0.005, solver="osqp")
    fast, _, ys_fast = _mpc_loop(p, 300, 0.52)
    assert fast.backend._raw is not None

    class WrapperOnly(OsqpBackend):
        def _setup(self, *args):
            super()._setup(*args)
            self._raw = None

    class Wrapped(LTVMPC):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            self.backend = WrapperOnly(self._pat, self.n_var, self.n_con, self.params)

    slow, _, ys_slow = _mpc_loop(p, 300, 0.52, cls=Wrapped)
    assert slow.backend._raw is None
    assert np.array_equal(ys_fast, ys_slow)


def test_mpc_crossed_or_non_finite_bounds_never_reach_osqp():
    p = MPCParams(u_max=0.019, du_max=0.005)
    mpc = LTVMPC(build_model("slew"), p, TS)
    ref = np.full(p.Np + 1, 0.5)
    w = np.zeros(p.Np)
    du = mpc.solve(np.array([0.5, 0.0, 0.0]), 0.0, 0.0, 3.5e6, 3.5e6, w, ref)
    assert mpc.last_info["qp_status"] == "solved" and math.isfinite(du)
    # a state so far outside that the free response overflows the output bounds: refused, fallback
    du = mpc.solve(np.array([1e300, 1e300, 0.0]), 0.0, 0.0, 3.5e6, 3.5e6, w, ref)
    assert mpc.last_info["qp_status"] == "invalid_qp" and mpc.last_info["fallback"] is not None
    assert math.isfinite(du) and abs(du) <= p.du_max


@pytest.mark.parametrize("bad, why", [
    ({"Nc": 12, "Np": 10}, "Nc must be <= Np"),
    ({"Q": -1.0}, "Q"),
    ({"R": -5.0}, "R"),
    ({"du_max": 0.0}, "du_max"),
    ({"Np": 0}, "Np"),
])
def test_mpc_params_refused_with_reason(bad, why):
    with pytest.raises(ValueError, match=why):
        MPCParams(**bad).validate()


# --- dead zone, PID, ADRC ----------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["hard", "smooth", "off"])
def test_deadzone_inverse_and_effective(mode):
    dz = DeadZoneCompensator(1e-3, mode, 1e-4)
    for u in (-0.019, -2e-3, -1e-5, 0.0, 3e-5, 5e-4, 0.01):
        i = dz.command(u)
        assert dz.inverse(i) == pytest.approx(u, abs=1e-12)
    if mode == "hard":
        assert dz.effective(dz.command(4e-3)) == pytest.approx(4e-3)
    if mode == "smooth":
        us = np.linspace(-3e-3, 3e-3, 601)
        cmd = np.array([dz.command(u) for u in us])
        assert np.all(np.diff(cmd) > 0)                            # continuous, monotone
        assert dz.effective(dz.command(1e-5)) == 0.0               # tiny demand keeps the valve shut
        assert dz.effective(dz.command(2e-3)) == pytest.approx(2e-3, rel=1e-6)


def test_pid_anti_windup_limits_integral():
    dz = DeadZoneCompensator(1e-3, "hard")
    c = PIDController(PIDParams(Kp=40, Ki=10, Kd=2), TS, dz, 0.02, max_error=10.0)
    c.reset(0.0, 0, 0)
    for _ in range(20000):                  # 20 s of a huge error: output saturates
        i = c.step(0.0, 0.0, 0.0, np.array([5.0]))
    assert i == pytest.approx(0.02, rel=1e-9)
    # the integral did not wind up: reversing the error leaves saturation at once
    for _ in range(5):
        i = c.step(10.0, 0.0, 0.0, np.array([5.0]))
    assert i < 0


def test_fhan_is_time_optimal_towards_the_target():
    assert fhan(-1.0, 0.0, 10.0, 0.01) == pytest.approx(10.0)      # far below: full accel up
    assert fhan(1.0, 0.0, 10.0, 0.01) == pytest.approx(-10.0)
    assert fhan(0.0, 0.0, 10.0, 0.01) == 0.0


def test_paper_adrc_gains_fail_routh():
    assert not ADRCParams().nominal_stable()                      # 3 * 10 < 50
    assert ADRCParams(k1=20.0, k2=10.0, k3=3.0).nominal_stable()


# --- configurations and factory ------------------------------------------------------------
def test_shipped_configs_load_and_build_both_axes():
    names = list_configs()
    for required in ("pltv_mpc", "ltv_mpc", "pltv_mpc_nofric", "pid", "adrc"):
        assert required in names
    for name in names:
        cfg = load_config(name)
        for axis in ("slew", "pitch"):
            c = make_controller(axis, cfg)
            assert c.preview >= 0
            flat = flatten_axis(cfg, axis)
            assert all(k.startswith(axis + ".") and k.count(".") == 2 for k in flat)
    pl = load_config("pltv_mpc_paper")  # the paper's optimum (pltv_mpc is the PSO-tuned set)
    assert pl.axis("slew").get("mpc").Np == 10 and pl.axis("slew").get("mpc").Q == 2e12


def test_flat_parameters_round_trip():
    cfg = load_config("pltv_mpc")
    flat = {**flatten_axis(cfg, "slew"), **flatten_axis(cfg, "pitch")}
    back = config_from_parameters(flat, "eso_mpc")
    assert flatten_axis(back, "pitch") == flatten_axis(cfg, "pitch")


def _cfg(**slew_mpc):
    return {"kind": "eso_mpc", "slew": {"mpc": slew_mpc}}


@pytest.mark.parametrize("data, why", [
    (_cfg(Np=5, Nc=8), "Nc must be <= Np"),
    (_cfg(R=-1.0), r"R must be in \[0, "),
    (_cfg(du_max=0.0), "du_max"),
    (_cfg(Np=2.5), "integer"),
    (_cfg(bogus=1), "unknown key"),
    ({"kind": "eso_mpc", "slew": {"eso": {"w0": 0.0}}}, "w0"),
    ({"kind": "eso_mpc", "slew": {"eso": {"w0": -30.0}}}, "w0"),
    ({"kind": "pid", "pitch": {"pid": {"Kp": -1.0}}}, "Kp"),
    ({"kind": "nonsense", "slew": {}}, "kind"),
    ({"kind": "eso_mpc", "slew": {"friction": {"mode": "magic"}}}, "mode"),
])
def test_invalid_configs_refused_with_reason(data, why):
    with pytest.raises(ValueError, match=why):
        parse_config(data)


def test_factory_refuses_bad_period_and_axis():
    with pytest.raises(ValueError, match="period"):
        make_controller("slew", "pltv_mpc", period_s=0.0)
    with pytest.raises(ValueError, match="period"):
        make_controller("slew", "pltv_mpc", period_s=-1e-3)
    with pytest.raises(ValueError, match="axis"):
        make_controller("yaw", "pltv_mpc")
    with pytest.raises(ValueError, match="too fast"):
        make_controller("slew", parse_config({"kind": "eso_mpc", "slew": {"eso": {"w0": 5000.0}}}))


# --- robustness of the step interface -------------------------------------------------------
@pytest.mark.parametrize("name", ["pltv_mpc", "pid", "adrc"])
def test_nan_measurement_never_reaches_the_valve(name):
    c = make_controller("pitch", name)
    p1, p2 = equilibrium_pressures("pitch")
    c.reset(0.05, p1, p2)
    ref = np.full(c.preview + 1, 0.051)
    for k in range(30):
        pos = float("nan") if k % 3 == 1 else 0.05
        i = c.step(pos, p1 if k != 7 else float("inf"), p2, ref)
        assert math.isfinite(i) and abs(i) <= 0.02
    assert c.diagnostics.rejected_inputs >= 10


def _controller_state(c) -> list[np.ndarray]:
    sup, mpc = c.supervisor, c.mpc
    return [a.copy() for a in (c._cs, c.eso.z, c.eso._zp, sup.state, sup.hist, sup.noise.state, mpc.plan,
                               mpc._ist, c.diagnostics.z)]


@pytest.mark.parametrize("steps_before", [0, 5])
def test_bad_reference_refused_before_state_changes(steps_before):
    """0 steps: the Python step checks the preview; 5 steps: the compiled period is set up and checks
    the numbers itself. Either way a refused reference changes nothing."""
    c = make_controller("slew", "pltv_mpc")
    c.reset(0.5, 3.5e6, 3.5e6)
    good = np.full(c.preview + 1, 0.5)
    for _ in range(steps_before):
        c.step(0.5, 3.5e6, 3.5e6, good)
    assert (c._period_args is not None) == (steps_before > 0)     # which path judged the reference
    before = _controller_state(c)
    with pytest.raises(ValueError, match="preview"):
        c.step(0.5, 3.5e6, 3.5e6, np.zeros(3))
    with pytest.raises(ValueError, match="1-D"):
        c.step(0.5, 3.5e6, 3.5e6, np.zeros((2, c.preview + 1)))
    for bad in (np.nan, np.inf, -np.inf):
        for where in (0, c.preview // 2, c.preview):
            ref = good.copy()
            ref[where] = bad
            with pytest.raises(ValueError, match="non-finite"):
                c.step(0.5, 3.5e6, 3.5e6, ref)
    after = _controller_state(c)
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(before, after, strict=True))
    # what the compiled call cannot take directly is converted first (a list, a strided view)
    i_list = c.step(0.5, 3.5e6, 3.5e6, good.tolist())
    i_view = c.step(0.5, 3.5e6, 3.5e6, np.repeat(good, 2)[::2])
    assert math.isfinite(i_list) and math.isfinite(i_view)


# --- standstill supervision (SPEC 4.2a) --------------------------------------------------------
def test_noise_estimator_measures_white_noise_and_ignores_a_slip():
    from drillarm_control.standstill import NoiseEstimator

    rng = np.random.default_rng(3)
    est = NoiseEstimator()
    sigma = 1e-6
    for y in 0.05 + sigma * rng.standard_normal(3000):
        est.update(float(y))
    assert est.sigma == pytest.approx(sigma, rel=0.2)
    quiet = NoiseEstimator()
    for k in range(3000):                       # ideal sensor: stuck, then a 30 um slip, stuck again
        quiet.update(0.05 + (30e-6 if k >= 1500 else 0.0) + (k - 1500) * 6e-6 * (1495 <= k < 1500))
    assert quiet.sigma < 1e-8


def _supervisor(stiction=450.0, **kw):
    from drillarm_control.standstill import StandstillParams, StandstillSupervisor

    return StandstillSupervisor(StandstillParams(**kw), build_model("pitch"), stiction, TS)


def _settle_in_hold(sup, y=0.06, f_h=2500.0, r=0.06, n=10):
    ref = np.full(n + 1, r)
    for _ in range(60):
        sup.observe(y, f_h)
        sup.update(ref, n, y, 0.0)
    assert sup.holding
    return ref


@pytest.mark.parametrize("stiction", [450.0, 0.0])
def test_slip_re_centres_the_force_target_on_the_revealed_load(stiction):
    """At breakaway F_h - F_L = s F_s (SPEC 2.2): a slip sets F* = F_h - s (1 + lead) F_s; with
    the friction model off (F_s = 0) the target stays at the pre-slip force."""
    sup = _supervisor(stiction, nudge_tol=0.0)
    ref = _settle_in_hold(sup)
    f_before = sup.f_filt
    sup.observe(0.06 - 3e-6, 2500.0)            # the piston slips down: the load rose above F_h + F_s
    sup.update(ref, 10, 0.06 - 3e-6, 0.0)
    assert sup.slips == 1 and sup.holding
    assert sup.f_target == pytest.approx(f_before + (1 + sup.p.slip_lead) * stiction)


def test_stuck_detection_is_noise_aware():
    rng = np.random.default_rng(5)
    sup = _supervisor()
    stuck = []
    for _ in range(4000):
        y = 0.06 + 1e-6 * rng.standard_normal()
        stuck.append(sup.observe(y, 2500.0))
    assert np.mean(stuck[1000:]) > 0.95           # a still axis seen through 1 um noise is stuck
    moving = [sup.observe(0.06 + 5e-3 * k * TS + 1e-6 * rng.standard_normal(), 2500.0) for k in range(500)]
    assert not any(moving[10:])                   # 5 mm/s is motion, not noise


def test_hold_nudges_an_offset_towards_the_target():
    sup = _supervisor()
    ref = _settle_in_hold(sup, y=0.06, r=0.06 + 8e-6)
    f0 = sup.f_target
    for _ in range(30):
        sup.observe(0.06, 2500.0)
        sup.update(ref, 10, 0.06, 0.0)
    assert sup.nudging and sup.f_target > f0      # ramps the force up, towards breakaway upwards
    ctrl_off = _supervisor(0.0)                   # without the stiction model: no nudging
    _settle_in_hold(ctrl_off, y=0.06, r=0.06 + 8e-6)
    assert not ctrl_off.nudging


@pytest.mark.parametrize("field, value", [("force_tau", 0.0), ("slip_lead", 1.5), ("nudge_max", -1),
                                          ("noise_k", -2.0), ("exit_window", 1e-7)])
def test_standstill_params_refused_with_reason(field, value):
    with pytest.raises(ValueError, match=field):
        parse_config({"kind": "eso_mpc", "pitch": {"standstill": {field: value}}})


def test_force_hold_keeps_the_valve_law_inside_limits():
    """In hold the current comes from the force law, still clamped and rate-limited."""
    c = make_controller("pitch", "pltv_mpc")
    p1, p2 = equilibrium_pressures("pitch")
    c.reset(0.06, p1, p2)
    ref = np.full(c.preview + 1, 0.06)
    i_prev = 0.0
    for k in range(200):
        dp = 2e5 if k > 100 else 0.0             # a sudden force error of ~770 N
        i = c.step(0.06, p1 - dp, p2, ref)
        assert abs(i) <= 0.02 and abs(i - i_prev) <= 0.005 + 1e-12
        i_prev = i
    assert c.diagnostics.holding and c.diagnostics.qp_status == "hold"
    assert i > 0                                  # pumps oil into chamber 1 to restore the force
