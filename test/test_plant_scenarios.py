"""Scenario files (SPEC 5): loading, references, loads, validation of bad files."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from drillarm_description.params import PlantParams
from drillarm_plant.plant import Plant
from drillarm_plant.scenarios import list_scenarios, load_scenario

SHIPPED = ["bolt_pattern", "paper_pitch", "paper_slew", "step_pitch", "step_slew",
           "tune_pitch", "tune_pitch_field", "tune_slew", "tune_slew_field"]  # tune_*: PSO cases


def quintic(t, t0, t1, a, b):
    """SPEC 5: q(t) = a + (b - a)(10 s^3 - 15 s^4 + 6 s^5), s = (t - t0)/(t1 - t0)."""
    s = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
    return a + (b - a) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)


def test_all_shipped_scenarios_are_listed_and_load():
    assert list_scenarios() == SHIPPED
    for name in SHIPPED:
        sc = load_scenario(name)
        assert sc.name == name and sc.duration_s > 0 and sc.axes
        plant = Plant(None, sc)   # every scenario starts at rest at its reference's initial value
        for axis, tr in plant.truth().items():
            assert tr["position"] == sc.axes[axis].initial and tr["velocity"] == 0.0


def test_paper_slew_reference_and_load_follow_spec_5():
    ax = load_scenario("paper_slew").axes["slew"]
    for t in (0.0, 1.99, 2.0, 4.5, 7.0, 11.0, 12.0, 16.0, 22.0, 25.0, 30.0, 40.0):
        expected = quintic(t, 2, 12, 0.2, 1.0) if t < 22 else quintic(t, 22, 30, 1.0, 0.5)
        assert ax.reference(t)[0] == pytest.approx(expected, abs=1e-12)
    # Quintic peak speed 15/8 (b - a)/(t1 - t0) at mid move; at rest outside moves.
    assert ax.reference(7.0)[1] == pytest.approx(1.875 * 0.8 / 10.0, rel=1e-12)
    assert ax.reference(26.0)[1] == pytest.approx(1.875 * -0.5 / 8.0, rel=1e-12)
    assert ax.reference(1.0)[1] == 0.0 and ax.reference(15.0)[1] == 0.0 and ax.reference(35.0)[1] == 0.0
    # Velocity is the derivative of position.
    t = np.linspace(2.5, 11.5, 50)
    num = (ax.reference(t + 1e-6)[0] - ax.reference(t - 1e-6)[0]) / 2e-6
    assert np.allclose(ax.reference(t)[1], num, rtol=1e-5, atol=1e-9)
    # Load: +2000 N m step at 16 s, plus 1000 sin(2 pi 0.5 (t - 34)) from 34 s.
    assert ax.load_at(15.999) == 0.0 and ax.load_at(16.0) == 2000.0
    assert ax.load_at(34.5) == pytest.approx(2000 + 1000 * math.sin(2 * math.pi * 0.5 * 0.5), rel=1e-12)


def test_paper_pitch_and_steps():
    ax = load_scenario("paper_pitch").axes["pitch"]
    assert ax.reference(4.0)[0] == pytest.approx(0.07, abs=1e-12)
    assert ax.reference(6.0)[0] == 0.12 and ax.reference(25.0)[0] == 0.06
    assert ax.load_at(12.0) == 1000.0
    assert ax.load_at(30.25) == pytest.approx(1000.0 + 500.0, rel=1e-12)
    step = load_scenario("step_slew").axes["slew"]       # t0 == t1: a step
    assert step.reference(0.1999) == (0.2, 0.0) and step.reference(0.2) == (0.3, 0.0)
    step = load_scenario("step_pitch").axes["pitch"]
    assert step.reference(0.2)[0] == 0.04 and step.reference(1.0)[0] == 0.04


def test_reference_is_vectorised_and_scalar_consistent():
    ax = load_scenario("bolt_pattern").axes["slew"]
    t = np.linspace(0, 38, 777)
    pos, vel = ax.reference(t)
    assert pos.shape == t.shape and vel.shape == t.shape
    assert all(pos[i] == ax.reference(float(t[i]))[0] for i in range(0, 777, 37))
    assert np.array_equal(ax.load_at(t), [ax.load_at(float(x)) for x in t])


def test_load_by_path_equals_load_by_name(tmp_path):
    by_name = load_scenario("paper_pitch")
    src = Path(__file__).resolve().parents[1] / "ros2_ws/src/drillarm_plant/drillarm_plant/scenarios"
    src = src / "paper_pitch.yaml"
    by_path = load_scenario(str(src))
    assert by_path.axes == by_name.axes and by_path.duration_s == by_name.duration_s
    copy = tmp_path / "mine.yaml"
    copy.write_text(src.read_text())
    assert load_scenario(copy).axes == by_name.axes


def test_bolt_pattern_applies_off_nominal_plant_and_real_sensors():
    plant = Plant(None, "bolt_pattern")
    nom, act = plant.nominal_params, plant.params
    assert act.slew.J_t == pytest.approx(1.2 * nom.slew.J_t, rel=1e-12)
    assert act.fluid.beta_e == pytest.approx(0.85 * nom.fluid.beta_e)
    assert act.pitch.friction.static == pytest.approx(1.3 * nom.pitch.friction.static)
    assert act.valve.u_dz == pytest.approx(1.5 * nom.valve.u_dz)
    assert plant.sensor_params.encoder_bits == 20 and not plant.sensor_params.ideal
    assert Plant(None, "bolt_pattern", apply_scenario_scales=False).params == PlantParams()


def test_unknown_scenario_name_lists_the_available_ones():
    with pytest.raises(ValueError, match="paper_slew"):
        load_scenario("no_such_scenario")
    with pytest.raises(ValueError, match="does not exist"):
        load_scenario("/nonexistent/x.yaml")


GOOD = {
    "name": "t", "duration_s": 10.0,
    "axes": {"slew": {"initial": 0.2, "moves": [{"t0": 1.0, "t1": 2.0, "to": 0.4}],
                      "load": [{"kind": "step", "t": 3.0, "amplitude": 10.0}]}},
}


def mutate(path: str, value):
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    keys = path.split(".")
    node = data
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if value is KeyError:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


BAD = [
    ("top-level unknown key", mutate("colour", "red"), "colour"),
    ("missing duration", mutate("duration_s", KeyError), "duration_s"),
    ("negative duration", mutate("duration_s", -1.0), "duration_s"),
    ("unknown axis", mutate("axes.yaw", {"initial": 0.0}), "yaw"),
    ("unknown axis key", mutate("axes.slew.speed", 1.0), "speed"),
    ("missing initial", mutate("axes.slew.initial", KeyError), "initial"),
    ("t1 before t0", mutate("axes.slew.moves.0.t1", 0.5), "t1"),
    ("move after end", mutate("axes.slew.moves.0.t1", 11.0), "t1"),
    ("string target", mutate("axes.slew.moves.0.to", "far"), "to"),
    ("bool time", mutate("axes.slew.moves.0.t0", True), "t0"),
    ("unknown move key", mutate("axes.slew.moves.0.speed", 2.0), "speed"),
    ("unknown load kind", mutate("axes.slew.load.0.kind", "ramp"), "kind"),
    ("sine without frequency", mutate("axes.slew.load.0.kind", "sine"), "frequency_hz"),
    ("unknown plant scale", mutate("plant", {"mass_scale": 1.1}), "mass_scale"),
    ("zero plant scale", mutate("plant", {"J_t_scale": 0.0}), "J_t_scale"),
    ("unknown sensor key", mutate("sensors", {"lidar": 1}), "lidar"),
    ("bad sensor value", mutate("sensors", {"encoder_noise_rad": -1.0}), "encoder_noise_rad"),
]


@pytest.mark.parametrize("what,data,key", BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_file_raises_naming_file_and_key(tmp_path, what, data, key):
    f = tmp_path / "bad_case.yaml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError) as e:
        load_scenario(f)
    assert "bad_case.yaml" in str(e.value) and key in str(e.value)


def test_overlapping_moves_and_broken_yaml_are_refused(tmp_path):
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    data["axes"]["slew"]["moves"].append({"t0": 1.5, "t1": 3.0, "to": 0.1})
    f = tmp_path / "overlap.yaml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=r"overlap\.yaml.*moves\[1\]\.t0"):
        load_scenario(f)
    f.write_text("name: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_scenario(f)
    f.write_text("- just\n- a list\n")
    with pytest.raises(ValueError, match="mapping"):
        load_scenario(f)
    assert load_scenario(_write(tmp_path, GOOD)).axes["slew"].reference(2.0)[0] == 0.4


def _write(tmp_path, data):
    f = tmp_path / "good.yaml"
    f.write_text(yaml.safe_dump(data))
    return f


def test_reference_outside_the_stops_is_refused_by_the_plant(tmp_path):
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    data["axes"]["slew"]["moves"][0]["to"] = 2.5
    with pytest.raises(ValueError, match="outside the stops"):
        Plant(None, load_scenario(_write(tmp_path, data)))
