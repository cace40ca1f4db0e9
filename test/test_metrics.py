"""SPEC 6 metrics on signals whose metrics are known in closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest
from drillarm_bringup.metrics import METRIC_KEYS, compute_metrics, hold_intervals

TS = 1e-3


def grid(T: float, ts: float = TS) -> np.ndarray:
    n = int(round(T / ts))
    return np.arange(n) * ts


def test_constant_error_closed_form():
    e, T = 0.01, 40.0
    t = grid(T)
    r = np.full_like(t, 1.0)
    y = r - e
    m = compute_metrics(t, r, y, np.zeros_like(t))
    assert set(METRIC_KEYS) <= set(m)
    assert m["MEAE"] == pytest.approx(e, rel=1e-12)
    assert m["SDAE"] == pytest.approx(0.0, abs=1e-15)
    assert m["IAE"] == pytest.approx(e * T, rel=1e-9)
    # left rectangle: e Ts^2 N(N-1)/2 = e T (T - Ts)/2, within Ts/T of e T^2 / 2
    assert m["ITAE"] == pytest.approx(e * T * (T - TS) / 2.0, rel=1e-9)
    assert m["ITAE"] == pytest.approx(e * T * T / 2.0, rel=2 * TS / T)
    assert m["max_abs_error"] == pytest.approx(e) and m["final_abs_error"] == pytest.approx(e)


def test_iae_is_duration_times_meae():
    # the paper's "ITAE" column is T * MEAE (SPEC 6 Note); with the ZOH rule IAE is exactly that
    rng = np.random.default_rng(3)
    t = grid(5.0)
    e = rng.normal(0, 1e-3, t.size)
    m = compute_metrics(t, e, np.zeros_like(t), np.zeros_like(t))
    assert m["IAE"] == pytest.approx(m["MEAE"] * t.size * TS, rel=1e-12)


def test_ramp_error_itae_is_cubic():
    a, T = 2e-3, 10.0
    t = grid(T, 1e-4)
    m = compute_metrics(t, a * t, np.zeros_like(t), np.zeros_like(t))
    assert m["IAE"] == pytest.approx(a * T**2 / 2, rel=1e-3)
    assert m["ITAE"] == pytest.approx(a * T**3 / 3, rel=1e-3)
    assert m["MEAE"] == pytest.approx(a * T / 2, rel=1e-3)
    assert m["final_abs_error"] == pytest.approx(a * t[-1])


def test_sine_error_mean_and_population_std():
    A, f, T = 3e-4, 2.0, 10.0  # integer number of periods
    t = grid(T)
    e = A * np.sin(2 * np.pi * f * t)
    m = compute_metrics(t, np.zeros_like(t), -e, np.zeros_like(t))
    mean_abs = 2 * A / math.pi
    assert m["MEAE"] == pytest.approx(mean_abs, rel=1e-4)
    # population std of |A sin|: sqrt(E[sin^2] - E|sin|^2) = A sqrt(1/2 - 4/pi^2)
    assert m["SDAE"] == pytest.approx(A * math.sqrt(0.5 - 4 / math.pi**2), rel=1e-4)
    assert m["IAE"] == pytest.approx(mean_abs * T, rel=1e-4)
    assert m["max_abs_error"] == pytest.approx(A, rel=1e-6)


def test_sdae_uses_population_std():
    t = np.arange(4) * TS
    err = np.array([0.0, 1.0, 0.0, 1.0])
    m = compute_metrics(t, err, np.zeros(4), np.zeros(4))
    assert m["SDAE"] == pytest.approx(0.5)  # ddof=0; the sample std would be 0.577


def test_error_sign_does_not_matter():
    t = grid(1.0)
    r = np.sin(t)
    y = np.cos(t)
    a = compute_metrics(t, r, y, np.zeros_like(t))
    b = compute_metrics(t, y, r, np.zeros_like(t))
    assert a == b


def test_itae_shifts_by_offset_times_iae():
    t = grid(2.0)
    e = 1e-3 * (1 + np.sin(5 * t))
    m0 = compute_metrics(t, e, np.zeros_like(t), np.zeros_like(t))
    m1 = compute_metrics(t + 3.0, e, np.zeros_like(t), np.zeros_like(t))
    assert m1["ITAE"] == pytest.approx(m0["ITAE"] + 3.0 * m0["IAE"], rel=1e-12)
    assert m1["IAE"] == pytest.approx(m0["IAE"], rel=1e-12)


def test_current_rms_peak_and_violations():
    t = grid(1.0)
    u = 0.02 * np.sin(2 * np.pi * 5 * t)
    m = compute_metrics(t, np.zeros_like(t), np.zeros_like(t), u, u_max=0.02, du_max=0.005)
    assert m["rms_current_A"] == pytest.approx(0.02 / math.sqrt(2), rel=1e-6)
    assert m["peak_current_A"] == pytest.approx(0.02, rel=1e-6)
    assert m["u_violations"] == 0 and m["du_violations"] == 0
    u2 = u.copy()
    u2[100] = 0.03   # one sample over the limit, two steps larger than 5 mA
    m2 = compute_metrics(t, np.zeros_like(t), np.zeros_like(t), u2, u_max=0.02, du_max=0.005)
    assert m2["u_violations"] == 1
    assert m2["du_violations"] == 2
    assert "u_violations" not in compute_metrics(t, t, t, u)


def test_gap_in_samples_is_held():
    # a dropped sample: the previous value holds over the gap (ZOH), IAE stays exact
    t = np.array([0.0, 1.0, 3.0, 4.0])
    e = np.array([1.0, 2.0, 3.0, 4.0])
    m = compute_metrics(t, e, np.zeros(4), np.zeros(4))
    assert m["IAE"] == pytest.approx(1 * 1 + 2 * 2 + 3 * 1 + 4 * 1)
    assert hold_intervals(t).tolist() == [1.0, 2.0, 1.0, 1.0]


@pytest.mark.parametrize("bad", ["nan", "length", "order", "empty", "shape"])
def test_bad_input_is_rejected(bad):
    t = grid(0.01)
    r = np.zeros_like(t)
    y = np.zeros_like(t)
    u = np.zeros_like(t)
    if bad == "nan":
        y = y.copy()
        y[3] = np.nan
    elif bad == "length":
        u = u[:-1]
    elif bad == "order":
        t = t[::-1]
    elif bad == "empty":
        t = r = y = u = np.array([])
    elif bad == "shape":
        r = np.zeros((t.size, 1))
    with pytest.raises(ValueError):
        compute_metrics(t, r, y, u)


def test_single_sample_needs_period():
    with pytest.raises(ValueError, match="period_s"):
        compute_metrics([0.0], [1.0], [0.0], [0.0])
    m = compute_metrics([0.0], [1.0], [0.0], [0.0], period_s=TS)
    assert m["IAE"] == pytest.approx(TS)
