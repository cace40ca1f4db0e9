"""Sensor models (SPEC 2.6): ideal by default, seeded noise, bit-for-bit repeatable.

Per sample (one per control period, at t_k) and axis, in this order:
1. white Gaussian noise (``*_noise_*`` sigma) on the true position and on each pressure;
2. quantisation to the resolution, rounding to the nearest count: slew encoder
   2 pi / 2^encoder_bits rad per count on the gear shaft, pitch ``displacement_resolution_m``;
   pressures ``pressure_resolution_pa``;
3. pressure transducer range: readings clipped to [0, pressure_full_scale_pa] (0 = no limit);
4. constant delay: the sample delivered at t_k is the one taken at t_(k - delay_periods)
   (the first sample is repeated until the line is full);
5. dropouts: each delivered sample is lost with probability ``dropout_probability``;
   ``dropout_mode = "hold"`` repeats the last delivered sample (a sample-and-hold bus,
   ``valid`` stays True), ``"invalid"`` delivers NaN values with ``valid = False``.

Randomness: one ``numpy.random.Generator`` per axis, seeded from (seed, axis index), drawing a
fixed number of variates per sample whatever is switched on, so the same seed always gives
the same outputs and one axis's stream does not depend on the other axis.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from drillarm_msgs_py import schema
from drillarm_msgs_py.schema import setting
from drillarm_msgs_py.topics import AXES

DROPOUT_MODES = ("hold", "invalid")
_BLOCK = 1024


class Measurement(NamedTuple):
    """What the sensors report at t_k for one axis.

    A named tuple rather than a frozen dataclass: one is made per axis and period on the
    offline loop's hot path, and a frozen dataclass is several times slower to construct
    (figures: README, "The offline loop's Python")."""

    position: float
    """Measured position: gear angle in rad (slew) or stroke in m (pitch)."""
    p1: float
    """Measured chamber-1 pressure, Pa."""
    p2: float
    """Measured chamber-2 pressure, Pa."""
    valid: bool = True
    """False for a dropped sample in ``dropout_mode = "invalid"`` (values are NaN then)."""


@dataclass(frozen=True)
class SensorParams:
    """Sensor non-idealities (SPEC 2.6). All zero = ideal sensors (the paper's setting).

    A parameter schema (drillarm_msgs_py.schema): plant_node declares each field as
    ``sensors.<field>`` (default: the scenario's), and the README table derives from it."""

    encoder_bits: int = setting(0, "slew encoder resolution per turn of the gear shaft (0 = ideal; field "
                                "case 20)", unit="bits", range=(0, 48))
    displacement_resolution_m: float = setting(0.0, "pitch displacement-sensor resolution (0 = ideal; field "
                                               "case 1e-6)", unit="m", range=(0.0, 1e3))
    encoder_noise_rad: float = setting(0.0, "white-noise sigma on the slew angle", unit="rad",
                                       range=(0.0, 1e3))
    displacement_noise_m: float = setting(0.0, "white-noise sigma on the pitch stroke", unit="m",
                                          range=(0.0, 1e3))
    pressure_noise_pa: float = setting(0.0, "white-noise sigma on each chamber pressure", unit="Pa",
                                       range=(0.0, 1e12))
    pressure_resolution_pa: float = setting(0.0, "pressure quantisation step (0 = ideal)", unit="Pa",
                                            range=(0.0, 1e12))
    pressure_full_scale_pa: float = setting(0.0, "transducer range: readings clipped to [0, full scale] "
                                            "(0 = unlimited; SPEC: 25e6)", unit="Pa", range=(0.0, 1e12))
    delay_periods: int = setting(0, "constant measurement delay", unit="periods", range=(0, 100000))
    dropout_probability: float = setting(0.0, "probability that a sample is lost", range=(0.0, 1.0))
    dropout_mode: str = setting("hold", "what a lost sample gives: hold (repeat the last) or invalid (NaN, "
                                "valid = False)", choices=DROPOUT_MODES)

    def validate(self) -> SensorParams:
        """Raise ValueError with the reason for a meaningless setting (schema: type, range, choices);
        return self."""
        try:
            schema.validate(self)
        except ValueError as exc:
            raise ValueError(f"sensors.{exc}") from None
        return self

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, object] | None) -> SensorParams:
        """Ideal sensors with ``overrides`` applied, each coerced to its declared type (a YAML ``1e-6``
        string is a number); unknown keys raise ValueError."""
        overrides = dict(overrides or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown sensor setting(s) {unknown}; known: {sorted(known)}")
        try:
            return schema.build(cls, overrides)
        except ValueError as exc:
            raise ValueError(f"sensors.{exc}") from None

    @property
    def ideal(self) -> bool:
        """True if every non-ideality is off."""
        return self == SensorParams(dropout_mode=self.dropout_mode)


def _quantise(x: float, step: float) -> float:
    return step * math.floor(x / step + 0.5) if step > 0.0 else x


class AxisSensor:
    """Position and pressure sensors of one axis. Call ``sample`` once per period, in order."""

    def __init__(self, axis: str, params: SensorParams, seed: int):
        if axis not in AXES:
            raise ValueError(f"unknown axis {axis!r}; expected one of {AXES}")
        self.params = params.validate()
        self.axis = axis
        if axis == "slew":
            self._res = 2.0 * math.pi / 2 ** params.encoder_bits if params.encoder_bits else 0.0
            self._sig = params.encoder_noise_rad
        else:
            self._res = params.displacement_resolution_m
            self._sig = params.displacement_noise_m
        self._ideal = params.ideal
        self._random = (self._sig > 0 or params.pressure_noise_pa > 0 or params.dropout_probability > 0)
        self._rng = np.random.default_rng([int(seed), AXES.index(axis)])
        self._i = _BLOCK
        self._noise: list[list[float]] = []
        self._unif: list[float] = []
        self._line: deque[Measurement] = deque(maxlen=params.delay_periods + 1)
        self._last: Measurement | None = None

    @property
    def ideal(self) -> bool:
        """True if every non-ideality is off: ``sample`` returns the true values as they are."""
        return self._ideal

    def _draw(self) -> tuple[float, float, float, float]:
        # Fixed number of variates per sample, drawn in blocks (cheap, same stream every run).
        if self._i >= _BLOCK:
            self._noise = self._rng.standard_normal((_BLOCK, 3)).tolist()
            self._unif = self._rng.random(_BLOCK).tolist()
            self._i = 0
        n0, n1, n2 = self._noise[self._i]
        u = self._unif[self._i]
        self._i += 1
        return n0, n1, n2, u

    def sample(self, position: float, p1: float, p2: float) -> Measurement:
        """The measurement delivered now, given the true values now."""
        if self._ideal:
            return Measurement(position, p1, p2)
        sp = self.params
        n0 = n1 = n2 = 0.0
        u = 1.0
        if self._random:
            n0, n1, n2, u = self._draw()
        pos = _quantise(position + self._sig * n0, self._res)
        q1 = _quantise(p1 + sp.pressure_noise_pa * n1, sp.pressure_resolution_pa)
        q2 = _quantise(p2 + sp.pressure_noise_pa * n2, sp.pressure_resolution_pa)
        if sp.pressure_full_scale_pa > 0.0:
            q1 = min(max(q1, 0.0), sp.pressure_full_scale_pa)
            q2 = min(max(q2, 0.0), sp.pressure_full_scale_pa)
        fresh = Measurement(pos, q1, q2)
        if not self._line:  # fill the delay line with the first sample
            self._line.extend([fresh] * (sp.delay_periods + 1))
        else:
            self._line.append(fresh)
        out = self._line[0]
        if u < sp.dropout_probability:
            if sp.dropout_mode == "invalid":
                out = Measurement(math.nan, math.nan, math.nan, valid=False)
            elif self._last is not None:
                out = self._last
        if out.valid:
            self._last = out
        return out
