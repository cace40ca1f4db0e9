"""Sensor model (SPEC 2.6): ideal default, resolution, noise, range, delay, dropouts, determinism."""
from __future__ import annotations

import math

import numpy as np
import pytest
from drillarm_plant.plant import Plant
from drillarm_plant.scenarios import AxisScenario, Scenario
from drillarm_plant.sensors import SensorParams

BOTH = Scenario("t", "", 10.0, {"slew": AxisScenario(0.7), "pitch": AxisScenario(0.05)})


def record(plant: Plant, n: int, current=lambda k: 0.006 * math.sin(0.01 * k)):
    """(measurements, truths) per axis over ``n`` periods, as float arrays [k, (pos, p1, p2)]."""
    meas = {a: [] for a in plant.axes}
    true = {a: [] for a in plant.axes}
    for k in range(n):
        m, t = plant.measure(), plant.truth()
        for a in plant.axes:
            meas[a].append((m[a].position, m[a].p1, m[a].p2, float(m[a].valid)))
            true[a].append((t[a]["position"], t[a]["p1"], t[a]["p2"]))
        plant.step({a: current(k) for a in plant.axes})
    return {a: np.array(v) for a, v in meas.items()}, {a: np.array(v) for a, v in true.items()}


def test_ideal_by_default_measure_is_truth():
    m, t = record(Plant(None, BOTH), 300)
    for a in ("slew", "pitch"):
        assert np.array_equal(m[a][:, :3], t[a])


def test_resolution_quantises_to_the_stated_step():
    sp = SensorParams(encoder_bits=20, displacement_resolution_m=1e-6)
    m, t = record(Plant(None, BOTH, sensor_params=sp), 500)
    q = 2 * math.pi / 2 ** 20            # 20 bit per turn of the gear shaft
    counts = m["slew"][:, 0] / q
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.abs(m["slew"][:, 0] - t["slew"][:, 0]).max() <= q / 2 * (1 + 1e-9)
    counts = m["pitch"][:, 0] / 1e-6
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.abs(m["pitch"][:, 0] - t["pitch"][:, 0]).max() <= 0.5e-6 * (1 + 1e-9)
    assert np.array_equal(m["slew"][:, 1:3], t["slew"][:, 1:3])  # pressures untouched


def test_noise_has_the_stated_sigma_and_zero_mean():
    sp = SensorParams(encoder_noise_rad=2e-5, displacement_noise_m=3e-6, pressure_noise_pa=5e4)
    m, t = record(Plant(None, BOTH, sensor_params=sp), 4000, current=lambda k: 0.0)  # at rest
    for a, sig in (("slew", 2e-5), ("pitch", 3e-6)):
        e = m[a][:, 0] - t[a][:, 0]
        assert np.std(e) == pytest.approx(sig, rel=0.06)
        assert abs(np.mean(e)) < 4 * sig / math.sqrt(len(e))
        assert np.std(m[a][:, 1] - t[a][:, 1]) == pytest.approx(5e4, rel=0.06)
    # Independent channels: the two pressure noises are uncorrelated.
    e1, e2 = m["slew"][:, 1] - t["slew"][:, 1], m["slew"][:, 2] - t["slew"][:, 2]
    assert abs(np.corrcoef(e1, e2)[0, 1]) < 0.06


def test_pressure_transducer_range_clips():
    sp = SensorParams(pressure_full_scale_pa=3.6e6)
    m, t = record(Plant(None, BOTH, sensor_params=sp), 800, current=lambda k: 0.02)
    assert m["slew"][:, 1:3].max() <= 3.6e6 and t["slew"][:, 1:3].max() > 3.6e6
    inside = t["slew"][:, 1] < 3.6e6
    assert np.array_equal(m["slew"][inside, 1], t["slew"][inside, 1])


def test_constant_delay_delivers_the_sample_from_d_periods_ago():
    d = 3
    m, t = record(Plant(None, BOTH, sensor_params=SensorParams(delay_periods=d)), 400)
    for a in ("slew", "pitch"):
        assert np.array_equal(m[a][d:, :3], t[a][:-d])
        assert np.all(m[a][:d, :3] == t[a][0])   # the first sample until the line is full


def test_dropouts_hold_or_flag_invalid():
    sp = SensorParams(dropout_probability=0.2, dropout_mode="hold")
    m, t = record(Plant(None, BOTH, sensor_params=sp, seed=3), 3000)
    stale = np.any(m["slew"][:, :3] != t["slew"], axis=1)
    assert stale.mean() == pytest.approx(0.2, abs=0.03)
    idx = np.nonzero(stale)[0]
    idx = idx[idx > 0]
    assert np.array_equal(m["slew"][idx, :3], m["slew"][idx - 1, :3])  # repeats the last delivered
    assert np.all(m["slew"][:, 3] == 1.0)
    sp = SensorParams(dropout_probability=0.2, dropout_mode="invalid")
    m, t = record(Plant(None, BOTH, sensor_params=sp, seed=3), 3000)
    bad = m["pitch"][:, 3] == 0.0
    assert bad.mean() == pytest.approx(0.2, abs=0.03)
    assert np.all(np.isnan(m["pitch"][bad, :3]))
    assert np.array_equal(m["pitch"][~bad, :3], t["pitch"][~bad])


def test_same_seed_gives_identical_outputs_different_seed_does_not():
    sp = SensorParams(encoder_bits=20, displacement_resolution_m=1e-6, encoder_noise_rad=2e-6,
                      displacement_noise_m=1e-6, pressure_noise_pa=2e4, delay_periods=2,
                      dropout_probability=0.05)
    runs = [record(Plant(None, "bolt_pattern", sensor_params=sp, seed=s), 1500) for s in (7, 7, 8)]
    for a in ("slew", "pitch"):
        assert np.array_equal(runs[0][0][a], runs[1][0][a])     # bit for bit
        assert np.array_equal(runs[0][1][a], runs[1][1][a])
        assert not np.array_equal(runs[0][0][a], runs[2][0][a])
        assert np.array_equal(runs[0][1][a], runs[2][1][a])     # the seed only touches sensors


def test_an_axis_noise_stream_does_not_depend_on_the_other_axis():
    sp = SensorParams(encoder_noise_rad=1e-5)
    both = record(Plant(None, BOTH, sensor_params=sp, seed=5), 200)[0]["slew"]
    alone = record(Plant(None, Scenario("t", "", 10.0, {"slew": AxisScenario(0.7)}), sensor_params=sp,
                         seed=5), 200)[0]["slew"]
    assert np.array_equal(both, alone)


def test_measure_is_stable_within_a_period():
    plant = Plant(None, "bolt_pattern", seed=1)
    assert plant.measure() == plant.measure()


@pytest.mark.parametrize("kw,field", [
    ({"encoder_noise_rad": -1e-6}, "encoder_noise_rad"),
    ({"encoder_bits": 2.5}, "encoder_bits"),
    ({"delay_periods": -1}, "delay_periods"),
    ({"dropout_probability": 1.5}, "dropout_probability"),
    ({"dropout_mode": "zero"}, "dropout_mode"),
    ({"pressure_full_scale_pa": math.nan}, "pressure_full_scale_pa"),
])
def test_bad_sensor_params_are_refused(kw, field):
    with pytest.raises(ValueError, match=field):
        SensorParams(**kw).validate()
    with pytest.raises(ValueError, match="unknown sensor setting"):
        SensorParams.from_overrides({"sonar": 1})
