"""The drill-arm plant (SPEC 2): both axes, loads, sensors, on the shared time grid.

Time: sample k is at t_k = k * period_ns (integer ns; seconds = t_ns / 1e9). At t_k the
plant is measured (``measure``), the controller computes u_k, and ``step`` integrates
[t_k, t_k + Ts] with u_k held (ZOH; SPEC 2.7), the external load following the scenario
linearly between t_k and t_k+1.

The ``params`` given are the nominal plant; the scenario's ``plant`` scale factors are
applied on top (SPEC 5, ``bolt_pattern``: the true plant is off nominal while the
controller keeps nominal values) unless ``apply_scenario_scales=False``. Sensors are the
scenario's (``Scenario.sensor_params()``) unless ``sensor_params`` is given.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from drillarm_description.params import PlantParams
from drillarm_msgs_py.topics import AXES

from ._kernels import PlantSlot
from ._kernels import advance as _advance
from .actuator import HydraulicAxis
from .pitch_axis import PitchAxis
from .scenarios import Scenario, load_scenario
from .sensors import AxisSensor, Measurement, SensorParams
from .slew_axis import SlewAxis

_AXIS_CLASSES = {"slew": SlewAxis, "pitch": PitchAxis}
_new_tuple = tuple.__new__


class Plant:
    """The simulated drill arm for one scenario.

    Parameters: ``params`` nominal plant parameters (None = SPEC defaults); ``scenario`` a
    Scenario or a scenario name/path; ``sensor_params`` None = the scenario's sensors;
    ``seed`` for sensor noise and dropouts; ``period_s`` the control period Ts.
    """

    def __init__(self, params: PlantParams | None, scenario: Scenario | str,
                 sensor_params: SensorParams | None = None, seed: int = 0, period_s: float = 0.001,
                 *, apply_scenario_scales: bool = True):
        self.scenario = load_scenario(scenario)
        nominal = (params if params is not None else PlantParams()).validate()
        self.nominal_params = nominal
        self.params = nominal.scaled(**self.scenario.plant) if apply_scenario_scales else nominal
        sp = sensor_params if sensor_params is not None else self.scenario.sensor_params()
        self.sensor_params = sp.validate()
        if not (isinstance(period_s, int | float) and math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a finite number > 0, got {period_s!r}")
        self.period_ns = int(round(period_s * 1e9))
        if self.period_ns < 1:
            raise ValueError(f"period_s = {period_s!r} is shorter than 1 ns")
        self.period_s = self.period_ns / 1e9
        self.seed = int(seed)
        self.axes: tuple[str, ...] = tuple(a for a in AXES if a in self.scenario.axes)
        self.k = 0
        self._axis: dict[str, HydraulicAxis] = {}
        self._sensor: dict[str, AxisSensor] = {}
        self._load_table: dict[str, list[float]] = {}
        self._ext_table: dict[str, list[float]] = {}
        n_tab = int(math.ceil(self.scenario.duration_s / self.period_s)) + 2
        t_tab = np.arange(n_tab, dtype=np.int64) * self.period_ns / 1e9
        for name in self.axes:
            sc = self.scenario.axes[name]
            ax = _AXIS_CLASSES[name](self.params, self.period_s)
            lo_stop, hi_stop = ax.prm[PlantSlot.XMIN] / ax.scale, ax.prm[PlantSlot.XMAX] / ax.scale
            for target in sc.targets:
                if not (lo_stop <= target <= hi_stop):
                    raise ValueError(f"scenario {self.scenario.source}: axes.{name}: reference value "
                                     f"{target!r} outside the stops [{lo_stop:.6g}, {hi_stop:.6g}]")
            # External load tabulated on the sample grid (cheap step/truth); evaluated beyond it.
            ext = np.asarray(sc.load_at(t_tab), dtype=float)
            self._ext_table[name] = ext.tolist()
            self._load_table[name] = np.asarray(ax.actuator_load(ext), dtype=float).tolist()
            ax.reset(sc.initial, self._load_table[name][0])
            self._axis[name] = ax
            self._sensor[name] = AxisSensor(name, self.sensor_params, self.seed)
        # What step() and _sample() touch per axis, gathered once (the offline loop's hot path):
        # the kernel's state and parameter vectors, sub-steps and length, the load table, the
        # axis's outputs, and the sensor (None when it is ideal: the measurement is the truth).
        self._run = tuple((name, ax.state, ax.prm, ax.substeps, ax.h, self._load_table[name], ax.outputs,
                           None if self._sensor[name].ideal else self._sensor[name])
                          for name, ax in self._axis.items())
        self._axis_set = frozenset(self.axes)
        self.clamp_count: dict[str, int] = {a: 0 for a in self.axes}
        """Number of commands clamped to +-u_max so far, per axis."""
        self.applied_current: dict[str, float] = {a: 0.0 for a in self.axes}
        """Current at the valve during the last period (after the clamp), A."""
        self._sample()

    # --- time -----------------------------------------------------------------------------
    @property
    def t_ns(self) -> int:
        """Time of the current sample, integer ns."""
        return self.k * self.period_ns

    @property
    def t(self) -> float:
        """Time of the current sample, s."""
        return self.k * self.period_ns / 1e9

    def _external_load(self, name: str, k: int) -> float:
        tab = self._ext_table[name]
        if k < len(tab):
            return tab[k]
        return float(self.scenario.axes[name].load_at(k * self.period_ns / 1e9))

    def _actuator_load(self, name: str, k: int) -> float:
        tab = self._load_table[name]
        if k < len(tab):
            return tab[k]
        return float(self._axis[name].actuator_load(self._external_load(name, k)))

    def external_load(self, name: str) -> float:
        """True external load now: T_w in N m (slew) or F_dist in N (pitch)."""
        return self._external_load(name, self.k)

    # --- interface --------------------------------------------------------------------------
    def measure(self) -> dict[str, Measurement]:
        """What the sensors report at t_k, per axis (the same objects however often it is called)."""
        return dict(self._meas)

    def truth(self) -> dict[str, dict[str, float]]:
        """True state per axis, keys = drillarm_msgs_py.types.GROUND_TRUTH_FIELDS."""
        out = {}
        k = self.k
        for name, _, _, _, _, _, outputs, _ in self._run:
            y, v, p1, p2 = outputs()
            out[name] = {
                "position": y,
                "velocity": v,
                "applied_current": self.applied_current[name],
                "external_load": self._external_load(name, k),
                "p1": p1,
                "p2": p2,
            }
        return out

    def step(self, currents: Mapping[str, float]) -> None:
        """Apply ``currents`` (A per axis, clamped to +-u_max and counted) over one period; k += 1.

        Every axis of the plant must be given a finite current; otherwise ValueError and
        nothing changes.
        """
        if currents.keys() != self._axis_set:
            raise ValueError(f"step() needs a current for exactly the axes {self.axes}, "
                             f"got {sorted(currents)}")
        u_max = self.params.valve.u_max
        applied = {}
        clamped = []
        for name in self.axes:
            u = currents[name]
            if type(u) is not float:
                try:
                    u = float(u)
                except (TypeError, ValueError):
                    raise ValueError(f"{name}: valve current must be a number, got {u!r}") from None
            if not math.isfinite(u):
                raise ValueError(f"{name}: valve current must be finite, got {u!r}")
            if u > u_max or u < -u_max:
                clamped.append(name)
                u = u_max if u > 0 else -u_max
            applied[name] = u
        for name in clamped:
            self.clamp_count[name] += 1
        k = self.k
        advance = _advance
        for name, state, prm, substeps, h, tab, _, _ in self._run:
            if k + 1 < len(tab):
                load0, load1 = tab[k], tab[k + 1]
            else:
                load0, load1 = self._actuator_load(name, k), self._actuator_load(name, k + 1)
            advance(state, prm, applied[name], load0, load1, substeps, h)
        self.applied_current = applied
        self.k = k + 1
        self._sample()

    def _sample(self) -> None:
        meas = {}
        for name, _, _, _, _, _, outputs, sensor in self._run:
            y, _, p1, p2 = outputs()
            # Measurement(y, p1, p2) without the named tuple's Python-level __new__ (hot path)
            meas[name] = (_new_tuple(Measurement, (y, p1, p2, True)) if sensor is None
                          else sensor.sample(y, p1, p2))
        self._meas = meas

    def axis(self, name: str) -> HydraulicAxis:
        """The axis model (state, parameter vector) for analysis and tests."""
        return self._axis[name]
