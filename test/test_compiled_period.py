"""The controller period in one compiled call (eso_mpc.eso_mpc_period) against the Python step.

Both paths run the same kernels (ESO, standstill supervisor, friction sequence, MPC period, valve
command) in the same order, so every command and every diagnostic must agree bit for bit along
closed loops that reach every branch: tracking, the force hold with slips and nudges (noisy
sensors, off-nominal plant), the MPC-regulated hold, no friction model, sensor dropouts and a lost
sensor. The supervisor's mean must also equal CPython's float ``sum`` exactly, since the Python
step computed it with ``sum`` before the kernels existed.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from drillarm_control.configs import make_controller
from drillarm_control.standstill import python_float_sum
from drillarm_plant.scenarios import load_scenario
from drillarm_sim.simulate import simulate

FIELDS = ("status", "qp_status", "iterations", "fallbacks", "rejected_inputs", "holding", "stuck",
          "u_effective_A", "friction_ff", "hold_entries", "slips", "hold_force_target", "noise_sigma")


def _run(config: str, scenario: str, axis: str, compiled: bool, seconds: float, sensor_params=None):
    ctl = make_controller(axis, config)
    ctl.compiled_period = compiled
    seen = []
    paths = {"compiled": 0}
    orig = ctl.step

    def step(position, p1, p2, ref):
        if ctl.compiled_period and ctl._n_delay == 0 and ctl.mpc.compiled_ready():
            paths["compiled"] += 1
        i = orig(position, p1, p2, ref)
        d = ctl.diagnostics
        seen.append((i, *(getattr(d, f) for f in FIELDS), *d.z.tolist(), ctl.mpc.last_info["predicted_y1"],
                     ctl.u, ctl.i, ctl.dropouts, ctl.dropouts_in_row))
        return i
    ctl.step = step
    simulate(scenario, config, duration_s=seconds, controllers={axis: ctl}, axes=(axis,),
             sensor_params=sensor_params)
    return seen, paths["compiled"]


def _same(a: list, b: list) -> bool:
    """Equal element by element, NaN equal to NaN (z of a lost step)."""
    return len(a) == len(b) and all(
        x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
        for ra, rb in zip(a, b, strict=True) for x, y in zip(ra, rb, strict=True))


@pytest.mark.parametrize("config, scenario, axis, seconds", [
    ("pltv_mpc", "paper_slew", "slew", 6.0),
    ("pltv_mpc", "paper_pitch", "pitch", 6.0),
    ("pltv_mpc", "bolt_pattern", "slew", 8.0),
    ("pltv_mpc_paper", "bolt_pattern", "pitch", 8.0),
    ("pltv_mpc_nofric", "paper_pitch", "pitch", 4.0),
    ("ltv_mpc", "paper_slew", "slew", 4.0),
])
def test_compiled_period_equals_the_python_step(config, scenario, axis, seconds):
    runs = {c: _run(config, scenario, axis, c, seconds) for c in (True, False)}
    (fast, n_fast), (slow, n_slow) = runs[True], runs[False]
    assert n_slow == 0 and n_fast == len(fast) - 1       # all but the first (stepwise DAQP set-up) period
    holds = sum(r[1 + FIELDS.index("holding")] for r in fast)
    qps = sum(r[1 + FIELDS.index("qp_status")] == "solved" for r in fast)
    assert holds > 100 and qps > 100                     # both branches ran
    assert _same(fast, slow)


def test_compiled_period_equals_the_python_step_through_dropouts_and_a_lost_sensor():
    """NaN samples (dropout_mode invalid): rejected inputs, and runs of them long enough that the
    controller closes the valve (sensor_lost) and re-starts; both paths through the same states."""
    sp = replace(load_scenario("paper_pitch").sensor_params(), dropout_probability=0.6,
                 dropout_mode="invalid")
    runs = {c: _run("pltv_mpc", "paper_pitch", "pitch", c, 4.0, sensor_params=sp) for c in (True, False)}
    fast, slow = runs[True][0], runs[False][0]
    status = [r[1 + FIELDS.index("status")] for r in fast]
    assert "rejected_input" in status and "sensor_lost" in status
    assert _same(fast, slow)


def test_the_check_fails_when_the_paths_differ():
    """The comparison above can fail: one ulp on one command is seen."""
    fast, _ = _run("pltv_mpc", "paper_slew", "slew", True, 0.3)
    other = [list(r) for r in fast]
    other[150][0] = np.nextafter(other[150][0], np.inf)
    assert not _same(fast, [tuple(r) for r in other])


@pytest.mark.parametrize("seed", range(5))
def test_supervisor_mean_is_cpython_sum(seed):
    rng = np.random.default_rng(seed)
    for n in (1, 2, 4, 7, 30):
        a = 0.06 + 1e-6 * rng.standard_normal(n) * 10.0 ** rng.integers(-3, 4, n)
        assert python_float_sum(a) == sum(a.tolist())
    b = np.array([1e16, 1.0, -1e16, 3.0])               # compensation matters here
    assert python_float_sum(b) == sum(b.tolist()) == 4.0
