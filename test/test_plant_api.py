"""Plant interface (brief: shared interfaces) and parameter validation."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from drillarm_description.params import FrictionParams, PlantParams
from drillarm_msgs_py.types import GROUND_TRUTH_FIELDS
from drillarm_plant.plant import Plant
from drillarm_plant.scenarios import load_scenario

P = PlantParams()


def test_time_axes_and_truth_fields():
    plant = Plant(P, load_scenario("bolt_pattern"))
    assert plant.axes == ("slew", "pitch") and plant.k == 0 and plant.t_ns == 0
    for _ in range(3):
        plant.step({"slew": 0.0, "pitch": 0.0})
    assert plant.k == 3 and plant.t_ns == 3 * 1_000_000 and plant.period_ns == 1_000_000
    truth = plant.truth()
    assert set(truth) == {"slew", "pitch"}
    for tr in truth.values():
        assert tuple(tr) == GROUND_TRUTH_FIELDS
    assert set(plant.measure()) == {"slew", "pitch"}
    assert Plant(P, "paper_pitch").axes == ("pitch",)


def test_external_load_in_truth_follows_the_scenario():
    plant = Plant(P, "paper_slew")
    while plant.k < 16000:
        plant.step({"slew": 0.0})
    assert plant.truth()["slew"]["external_load"] == 2000.0
    plant.step({"slew": 0.0})
    assert plant.truth()["slew"]["external_load"] == 2000.0


def test_currents_are_clamped_and_counted():
    plant = Plant(P, "bolt_pattern")
    plant.step({"slew": 0.5, "pitch": -0.021})
    tr = plant.truth()
    assert tr["slew"]["applied_current"] == P.valve.u_max and tr["pitch"]["applied_current"] == -P.valve.u_max
    plant.step({"slew": 0.019, "pitch": 0.0})
    assert plant.clamp_count == {"slew": 1, "pitch": 1}
    assert plant.truth()["slew"]["applied_current"] == 0.019


def test_an_axis_reset_after_construction_is_what_the_plant_steps_and_measures():
    # Plant gathers each axis's state vector once (its hot path); a reset must act on that vector.
    plant = Plant(P, "paper_pitch")                      # ideal sensors: measured = true
    start = plant.truth()["pitch"]["position"]
    plant.axis("pitch").reset(start + 0.03, plant._actuator_load("pitch", 0))
    plant.step({"pitch": 0.0})
    # at rest in equilibrium with the valve closed and stuck by friction, the piston stays put
    assert plant.truth()["pitch"]["position"] == pytest.approx(start + 0.03, abs=1e-9)
    assert plant.measure()["pitch"].position == plant.truth()["pitch"]["position"]


@pytest.mark.parametrize("currents", [
    {"slew": math.nan, "pitch": 0.0}, {"slew": 0.0, "pitch": math.inf}, {"slew": 0.0},
    {"slew": 0.0, "pitch": 0.0, "yaw": 0.0}, {"slew": "fast", "pitch": 0.0}, {"slew": 0.03, "pitch": None},
])
def test_bad_currents_raise_and_change_nothing(currents):
    plant = Plant(P, "bolt_pattern")
    plant.step({"slew": 0.004, "pitch": 0.004})
    before = (plant.k, plant.truth(), dict(plant.clamp_count), plant.measure())
    with pytest.raises(ValueError):
        plant.step(currents)
    assert (plant.k, plant.truth(), dict(plant.clamp_count), plant.measure()) == before


def replace(path: str, value) -> PlantParams:
    part, name = path.split(".", 1)
    if "." in name:
        sub, leaf = name.split(".")
        inner = dataclasses.replace(getattr(getattr(P, part), sub), **{leaf: value})
        return dataclasses.replace(P, **{part: dataclasses.replace(getattr(P, part), **{sub: inner})})
    return dataclasses.replace(P, **{part: dataclasses.replace(getattr(P, part), **{name: value})})


@pytest.mark.parametrize("path,value,reason", [
    ("pitch.V_10", -1e-3, "V_10"),
    ("slew.V_mt", 0.0, "V_mt"),
    ("slew.substeps", 0, "substeps"),
    ("pitch.substeps", 2.5, "substeps"),
    ("valve.u_dz", 0.02, "u_dz must be < u_max"),
    ("valve.u_dz", -0.001, "u_dz"),
    ("fluid.beta_e", math.nan, "beta_e"),
    ("fluid.p_0", 8e6, "p_0"),
    ("slew.theta_max", -1.0, "theta_min < theta_max"),
    ("pitch.friction.static", 100.0, "static"),
    ("slew.friction.v_stribeck", 0.0, "v_stribeck"),
])
def test_invalid_params_are_refused_with_the_reason(path, value, reason):
    bad = replace(path, value)
    with pytest.raises(ValueError, match=reason):
        bad.validate()
    with pytest.raises(ValueError, match=reason):
        Plant(bad, "bolt_pattern")


def test_too_few_substeps_for_the_stiff_modes_is_refused():
    with pytest.raises(ValueError, match="raise substeps"):
        Plant(replace("slew.substeps", 1), "step_slew")


def test_scaled_copies_change_only_what_they_name():
    s = P.scaled(J_t_scale=1.2, beta_e_scale=0.85, friction_scale=1.3, dead_zone_scale=1.5)
    assert s.slew.J_t == pytest.approx(1.2 * P.slew.J_t)
    assert s.slew.J_m == pytest.approx(1.2 * P.slew.J_m) and s.slew.J_w == pytest.approx(1.2 * P.slew.J_w)
    assert s.fluid.beta_e == pytest.approx(0.85 * P.fluid.beta_e)
    assert s.valve.u_dz == pytest.approx(1.5 * P.valve.u_dz)
    for axis in ("slew", "pitch"):
        f0, f1 = getattr(P, axis).friction, getattr(s, axis).friction
        assert (f1.coulomb, f1.static, f1.viscous) == pytest.approx((1.3 * f0.coulomb, 1.3 * f0.static,
                                                                      1.3 * f0.viscous))
        assert f1.v_stribeck == f0.v_stribeck
    assert s.pitch.m_c == P.pitch.m_c and s.slew.D_m == P.slew.D_m and s.valve.u_max == P.valve.u_max
    assert P.scaled() == P and P == PlantParams()
    with pytest.raises(ValueError, match="dead_zone_scale"):
        P.scaled(dead_zone_scale=-1.0)
    with pytest.raises(ValueError, match="u_dz must be < u_max"):
        P.scaled(dead_zone_scale=25.0)


def test_friction_params_are_typed_and_frozen():
    f = FrictionParams(coulomb=1.0, static=2.0, v_stribeck=0.1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.static = 3.0  # type: ignore[misc]
    assert np.isclose(P.slew.B_t, 0.625) and np.isclose(P.slew.J_t, 0.2075)
