"""Valve (SPEC 2.1) and friction (SPEC 2.2) laws through their Python-side views."""
from __future__ import annotations

import math

import pytest
from drillarm_description.params import PlantParams
from drillarm_plant.friction import holds, sliding_friction
from drillarm_plant.valve import clamp_current, flows, signed_sqrt, spool_opening

P = PlantParams()
FL, VA = P.fluid, P.valve


def test_clamp_then_dead_zone():
    assert clamp_current(0.05, VA) == (VA.u_max, True) and clamp_current(-0.001, VA) == (-0.001, False)
    with pytest.raises(ValueError):
        clamp_current(math.nan, VA)
    assert spool_opening(0.999 * VA.u_dz, VA) == 0.0 and spool_opening(-0.999 * VA.u_dz, VA) == 0.0
    assert spool_opening(0.005, VA) == pytest.approx(VA.k_v * (0.005 - VA.u_dz))
    assert spool_opening(-0.005, VA) == pytest.approx(-VA.k_v * (0.005 - VA.u_dz))
    assert spool_opening(1.0, VA) == pytest.approx(VA.k_v * (VA.u_max - VA.u_dz))


def test_orifice_flows_direction_and_reverse_flow():
    # All drops here are >= 1 MPa = 100 dp_laminar: the regularised root is within (1/100)^2/4.
    k = VA.c_d * VA.w_v * math.sqrt(2 / FL.rho) * VA.k_v * (0.01 - VA.u_dz)
    q1, q2 = flows(0.01, 3e6, 2e6, FL, VA)
    assert q1 == pytest.approx(k * math.sqrt(FL.p_s - 3e6), rel=3e-5)
    assert q2 == pytest.approx(k * math.sqrt(2e6 - FL.p_0), rel=3e-5)
    q1, q2 = flows(-0.01, 3e6, 2e6, FL, VA)
    assert q1 == pytest.approx(-k * math.sqrt(3e6), rel=3e-5)      # out of chamber 1 to tank
    assert q2 == pytest.approx(-k * math.sqrt(5e6), rel=3e-5)      # into chamber 2 from supply
    q1, _ = flows(0.01, FL.p_s + 1e6, 2e6, FL, VA)      # chamber above supply: flows back
    assert q1 == pytest.approx(-k * math.sqrt(1e6), rel=3e-5)


def test_regularised_root_is_laminar_near_zero_and_turbulent_beyond():
    w = VA.dp_laminar
    assert signed_sqrt(0.0, VA) == 0.0
    assert signed_sqrt(0.01 * w, VA) == pytest.approx(0.01 * w / math.sqrt(w), rel=1e-3)  # linear
    for dp in (10 * w, 100 * w, -10 * w):
        assert signed_sqrt(dp, VA) == pytest.approx(math.copysign(math.sqrt(abs(dp)), dp), rel=2.5e-3)


def test_stribeck_curve_and_breakaway():
    f = P.pitch.friction
    assert sliding_friction(1e-9, f) == pytest.approx(f.static, rel=3e-5)     # starts at F_s
    assert sliding_friction(-1e-9, f) == pytest.approx(-f.static, rel=3e-5)
    v = 20 * f.v_stribeck                                                     # Stribeck decayed
    assert sliding_friction(v, f) == pytest.approx(f.coulomb + f.viscous * v, rel=3e-5)
    assert sliding_friction(f.v_stribeck, f) < f.static
    assert holds(0.99 * f.static, f) and not holds(1.01 * f.static, f)
