"""Scenario loader (SPEC 5): the YAML files in ``drillarm_plant/scenarios/`` are the one source.

A scenario gives, per axis, the initial reference value, a list of moves and a list of load
events, plus the plant's off-nominal scale factors and sensor overrides:

- move ``{t0, t1, to}``: quintic ``q(t) = a + (b - a)(10 s^3 - 15 s^4 + 6 s^5)``,
  ``s = (t - t0)/(t1 - t0)``, from the previous target ``a`` to ``b = to``; ``t0 == t1`` is a
  step at ``t0``. Moves are sequential (each starts at or after the previous one's end).
- load ``{kind: step, t, amplitude}``: ``amplitude`` for ``t' >= t``;
  ``{kind: sine, t, amplitude, frequency_hz}``: ``amplitude sin(2 pi f (t' - t))`` for
  ``t' >= t``. Units: N m on the gear shaft (slew T_w), N on the piston (pitch F_dist, added
  to the static F_0).
- ``plant``: keyword arguments of ``PlantParams.scaled`` (``J_t_scale``, ``beta_e_scale``,
  ``friction_scale``, ``dead_zone_scale``); ``sensors``: fields of ``SensorParams``.

Every file is validated when loaded: unknown keys, missing keys, non-numbers, bad times
raise ValueError naming the file and the key.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import yaml
from drillarm_msgs_py.topics import AXES

from .sensors import SensorParams

SCALE_KEYS = ("J_t_scale", "beta_e_scale", "friction_scale", "dead_zone_scale")
_TOP_KEYS = {"name", "description", "duration_s", "axes", "plant", "sensors"}
_AXIS_KEYS = {"initial", "moves", "load"}
_MOVE_KEYS = {"t0", "t1", "to"}
_LOAD_KEYS = {"step": {"kind", "t", "amplitude"}, "sine": {"kind", "t", "amplitude", "frequency_hz"}}


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``2.0e4`` and ``1e4`` as floats (YAML 1.2; PyYAML's 1.1
    resolver wants a signed exponent and would return the string "2.0e4")."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


@dataclass(frozen=True)
class Move:
    """Quintic move from the previous target to ``to`` over [t0, t1] s (a step if t0 == t1)."""

    t0: float
    t1: float
    to: float


@dataclass(frozen=True)
class LoadEvent:
    """External-load component: ``step`` or ``sine`` starting at ``t`` s."""

    kind: str
    t: float
    amplitude: float
    frequency_hz: float = 0.0


def _scalar_out(t, *arrays):
    if np.ndim(t) == 0:
        out = tuple(float(a) for a in arrays)
    else:
        out = arrays
    return out if len(out) > 1 else out[0]


@dataclass(frozen=True)
class AxisScenario:
    """One axis of a scenario: reference and external load as functions of time."""

    initial: float
    moves: tuple[Move, ...] = ()
    load: tuple[LoadEvent, ...] = ()

    def reference(self, t: float | np.ndarray) -> tuple:
        """(position, velocity) of the reference at time(s) ``t`` s (numpy-vectorised)."""
        tt = np.asarray(t, dtype=float)
        pos = np.full(tt.shape, float(self.initial))
        vel = np.zeros(tt.shape)
        prev = float(self.initial)
        for m in self.moves:
            if m.t1 == m.t0:
                pos = np.where(tt >= m.t0, m.to, pos)
            else:
                dur = m.t1 - m.t0
                s = np.clip((tt - m.t0) / dur, 0.0, 1.0)
                d = m.to - prev
                inside = (tt > m.t0) & (tt < m.t1)
                q = prev + d * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)
                pos = np.where(tt >= m.t1, m.to, np.where(inside, q, pos))
                vel = np.where(inside, d * 30.0 * s * s * (1.0 - s) ** 2 / dur, vel)
            prev = m.to
        return _scalar_out(t, pos, vel)

    def load_at(self, t: float | np.ndarray) -> float | np.ndarray:
        """External load at time(s) ``t``: N m on the gear shaft (slew) or N on the piston (pitch)."""
        tt = np.asarray(t, dtype=float)
        out = np.zeros(tt.shape)
        for ev in self.load:
            on = tt >= ev.t
            if ev.kind == "step":
                out = out + np.where(on, ev.amplitude, 0.0)
            else:
                wave = ev.amplitude * np.sin(2.0 * np.pi * ev.frequency_hz * (tt - ev.t))
                out = out + np.where(on, wave, 0.0)
        return _scalar_out(t, out)

    def trajectory_points(self) -> tuple[tuple[int, float, float, float], ...]:
        """The reference as trajectory points ``(time_from_start ns, position, velocity, acceleration)``
        from t = 0 (SPEC 4.6): the initial value, then each move's start and end at rest (a step is two
        points at one time). Sampled as a trajectory they give :meth:`reference` to the last bit."""
        pts = [(0, float(self.initial), 0.0, 0.0)]
        prev = float(self.initial)
        for m in self.moves:
            t0, t1 = int(round(m.t0 * 1e9)), int(round(m.t1 * 1e9))
            if t0 > pts[-1][0]:
                pts.append((t0, prev, 0.0, 0.0))
            pts.append((t1, float(m.to), 0.0, 0.0))
            prev = float(m.to)
        return tuple(pts)

    @property
    def targets(self) -> tuple[float, ...]:
        """Every reference value the axis rests at (initial and each move's target)."""
        return (self.initial, *(m.to for m in self.moves))


@dataclass(frozen=True)
class Scenario:
    """A whole run (SPEC 5)."""

    name: str
    description: str
    duration_s: float
    axes: dict[str, AxisScenario]
    plant: dict[str, float] = field(default_factory=dict)
    """Off-nominal scale factors for ``PlantParams.scaled`` (empty = nominal plant)."""
    sensors: dict[str, object] = field(default_factory=dict)
    """Overrides of the ideal ``SensorParams``."""
    source: str = ""
    """File the scenario was read from."""

    def sensor_params(self) -> SensorParams:
        """Sensor parameters of this scenario (ideal plus its overrides)."""
        return SensorParams.from_overrides(self.sensors)


# --- loading -----------------------------------------------------------------------------
def _scenario_dir():
    return resources.files("drillarm_plant").joinpath("scenarios")


def list_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package, sorted."""
    return sorted(p.name[:-5] for p in _scenario_dir().iterdir() if p.name.endswith(".yaml"))


class _Checker:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, why: str):
        raise ValueError(f"scenario {self.source}: {key}: {why}")

    def keys(self, d, allowed: set[str], required: set[str], key: str) -> None:
        if not isinstance(d, Mapping):
            self.fail(key, f"expected a mapping, got {type(d).__name__}")
        unknown = sorted(set(d) - allowed)
        if unknown:
            self.fail(f"{key}.{unknown[0]}" if key else str(unknown[0]),
                      f"unknown key (allowed: {sorted(allowed)})")
        missing = sorted(required - set(d))
        if missing:
            self.fail(f"{key}.{missing[0]}" if key else missing[0], "required key is missing")

    def number(self, v, key: str, lo: float = -math.inf, hi: float = math.inf, lo_open=False) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            self.fail(key, f"expected a finite number, got {v!r}")
        if v < lo or v > hi or (lo_open and v == lo):
            self.fail(key, f"{v!r} is outside {'(' if lo_open else '['}{lo}, {hi}]")
        return float(v)


def _parse(data, source: str) -> Scenario:
    ck = _Checker(source)
    ck.keys(data, _TOP_KEYS, {"name", "duration_s", "axes"}, "")
    name = data["name"]
    if not isinstance(name, str) or not name:
        ck.fail("name", f"expected a non-empty string, got {name!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        ck.fail("description", f"expected a string, got {desc!r}")
    duration = ck.number(data["duration_s"], "duration_s", 0.0, lo_open=True)
    axes_in = data["axes"]
    ck.keys(axes_in, set(AXES), set(), "axes")
    if not axes_in:
        ck.fail("axes", "at least one axis is required")
    axes: dict[str, AxisScenario] = {}
    for ax in AXES:
        if ax not in axes_in:
            continue
        a = axes_in[ax]
        key = f"axes.{ax}"
        ck.keys(a, _AXIS_KEYS, {"initial"}, key)
        initial = ck.number(a["initial"], f"{key}.initial")
        moves: list[Move] = []
        prev_end = 0.0
        mv_in = a.get("moves") or []
        if not isinstance(mv_in, list):
            ck.fail(f"{key}.moves", "expected a list")
        for i, m in enumerate(mv_in):
            mk = f"{key}.moves[{i}]"
            ck.keys(m, _MOVE_KEYS, _MOVE_KEYS, mk)
            t0 = ck.number(m["t0"], f"{mk}.t0", 0.0, duration)
            t1 = ck.number(m["t1"], f"{mk}.t1", 0.0, duration)
            if t1 < t0:
                ck.fail(f"{mk}.t1", f"ends before it starts (t0 = {t0}, t1 = {t1})")
            if t0 < prev_end:
                ck.fail(f"{mk}.t0", f"starts at {t0} s, before the previous move ends ({prev_end} s)")
            moves.append(Move(t0, t1, ck.number(m["to"], f"{mk}.to")))
            prev_end = t1
        loads: list[LoadEvent] = []
        ld_in = a.get("load") or []
        if not isinstance(ld_in, list):
            ck.fail(f"{key}.load", "expected a list")
        for i, ev in enumerate(ld_in):
            lk = f"{key}.load[{i}]"
            kind = ev.get("kind") if isinstance(ev, Mapping) else None
            if kind not in _LOAD_KEYS:
                ck.fail(f"{lk}.kind", f"expected one of {sorted(_LOAD_KEYS)}, got {kind!r}")
            ck.keys(ev, _LOAD_KEYS[kind], _LOAD_KEYS[kind], lk)
            t = ck.number(ev["t"], f"{lk}.t", 0.0, duration)
            amp = ck.number(ev["amplitude"], f"{lk}.amplitude")
            f_hz = 0.0
            if kind == "sine":
                f_hz = ck.number(ev["frequency_hz"], f"{lk}.frequency_hz", 0.0, lo_open=True)
            loads.append(LoadEvent(kind, t, amp, f_hz))
        axes[ax] = AxisScenario(initial, tuple(moves), tuple(loads))
    plant = data.get("plant") or {}
    ck.keys(plant, set(SCALE_KEYS), set(), "plant")
    plant = {k: ck.number(v, f"plant.{k}", 0.0, lo_open=True) for k, v in plant.items()}
    sensors = dict(data.get("sensors") or {})
    try:
        SensorParams.from_overrides(sensors)
    except (TypeError, ValueError) as e:
        ck.fail("sensors", str(e))
    return Scenario(name, desc, duration, axes, plant, sensors, source)


def load_scenario(name_or_path: str | Path | Scenario) -> Scenario:
    """Load a shipped scenario by name (``list_scenarios()``) or a YAML file by path."""
    if isinstance(name_or_path, Scenario):
        return name_or_path
    s = str(name_or_path)
    if isinstance(name_or_path, Path) or s.endswith((".yaml", ".yml")) or "/" in s:
        path = Path(s)
        if not path.is_file():
            raise ValueError(f"scenario file {s!r} does not exist")
        text, source = path.read_text(), str(path)
    else:
        res = _scenario_dir().joinpath(f"{s}.yaml")
        if not res.is_file():
            raise ValueError(f"unknown scenario {s!r}; available: {list_scenarios()}")
        text, source = res.read_text(), f"{s}.yaml"
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as e:
        raise ValueError(f"scenario {source}: not valid YAML: {e}") from e
    return _parse(data, source)
