"""Named controller configurations and the controller factory.

A configuration is a YAML file in ``config/`` (or any path) in ROS 2 parameter-file
layout, so ``controller_node`` can load it with ``--params-file``::

    /**:
      ros__parameters:
        config_name: pltv_mpc
        kind: eso_mpc                 # eso_mpc | pid | adrc
        slew:
          mpc: {Np: 10, Nc: 3, Q: 2.0e+12, ...}
          ...
        pitch: {...}

ROS flattens nested keys with dots, so the node sees flat parameters per axis like
``slew.mpc.Np`` (:func:`flatten_axis` / :func:`config_from_parameters` convert both ways).
Values are SI (A, s, rad or m) except the MPC weights, which act on y in rad or m and u
in mA (SPEC 4.2), and the baseline gains, which are the paper's numbers with u in mA.

Every section is checked against its dataclass: unknown keys, wrong types and values
outside their range raise ValueError with the reason (e.g. ``Nc > Np``, a negative
weight, a zero or negative rate).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import yaml

from .adrc import ADRCController, ADRCParams
from .base import check_axis
from .deadzone import MODES as DZ_MODES
from .deadzone import DeadZoneCompensator
from .eso import ModelESO
from .eso_mpc import EsoMpcController
from .friction_ff import MODES as FRICTION_MODES
from .friction_ff import FrictionFeedforward
from .ltv_mpc import LTVMPC, MPCParams
from .model import build_model
from .pid import PIDController, PIDParams
from .standstill import StandstillParams

CONFIG_DIR = Path(__file__).resolve().parent / "config"
KINDS: tuple[str, ...] = ("eso_mpc", "pid", "adrc")


@dataclass(frozen=True)
class ESOParams:
    """Observer settings (SPEC 4.1)."""

    w0: float = 100.0
    """Bandwidth: all four poles of the discretised error dynamics at exp(-w0 Ts), rad/s."""
    grid_step: float = 1e-3
    """Stroke grid of the precomputed pitch discretisation, m."""

    def validate(self, prefix: str = "eso") -> ESOParams:
        for name in ("w0", "grid_step"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{prefix}: {name} must be a finite number > 0, got {v!r}")
        return self


@dataclass(frozen=True)
class FrictionParamsFF:
    """Friction feedforward settings (SPEC 3)."""

    mode: str = "reference"
    """'reference' (at the reference velocity), 'state' (at the ESO state, paper) or 'off'."""
    eps: float = 0.0
    """Regularisation velocity of sgn() in output units (rad/s or m/s); 0 = v_f / 10."""
    clip_fraction: float = 0.25
    """Clip of the feedforward as a fraction of b u_max."""

    def validate(self, prefix: str = "friction") -> FrictionParamsFF:
        if self.mode not in FRICTION_MODES:
            raise ValueError(f"{prefix}: mode must be one of {FRICTION_MODES}, got {self.mode!r}")
        if not (math.isfinite(self.eps) and self.eps >= 0):
            raise ValueError(f"{prefix}: eps must be a velocity >= 0 (0 = default), got {self.eps!r}")
        if not (math.isfinite(self.clip_fraction) and self.clip_fraction > 0):
            raise ValueError(f"{prefix}: clip_fraction must be > 0, got {self.clip_fraction!r}")
        return self


@dataclass(frozen=True)
class DeadZoneParams:
    """Dead-zone compensation settings (SPEC 3, 4.2a)."""

    mode: str = "smooth"
    """'smooth' (u_dz tanh(u/width)), 'hard' (u_dz sgn(u)) or 'off'."""
    width: float = 1e-4
    """Smoothing width, A."""

    def validate(self, prefix: str = "deadzone") -> DeadZoneParams:
        if self.mode not in DZ_MODES:
            raise ValueError(f"{prefix}: mode must be one of {DZ_MODES}, got {self.mode!r}")
        if not (math.isfinite(self.width) and self.width > 0):
            raise ValueError(f"{prefix}: width must be a current > 0 A, got {self.width!r}")
        return self


@dataclass(frozen=True)
class MonitorParams:
    """Divergence monitor of the baselines."""

    max_error: float = 0.0
    """|r - y| above which the loop is flagged 'unstable', rad or m; 0 = half the axis range."""

    def validate(self, prefix: str = "monitor") -> MonitorParams:
        if not (math.isfinite(self.max_error) and self.max_error >= 0):
            raise ValueError(f"{prefix}: max_error must be >= 0, got {self.max_error!r}")
        return self


_SECTIONS: dict[str, dict[str, type]] = {
    "eso_mpc": {"mpc": MPCParams, "eso": ESOParams, "friction": FrictionParamsFF, "deadzone": DeadZoneParams,
                "standstill": StandstillParams},
    "pid": {"pid": PIDParams, "deadzone": DeadZoneParams, "monitor": MonitorParams},
    "adrc": {"adrc": ADRCParams, "deadzone": DeadZoneParams, "monitor": MonitorParams},
}
# limits that come from the plant, not from the configuration
_DERIVED = {"mpc": {"u_max", "y_min", "y_max"}, "pid": {"u_max"}, "adrc": {"u_max"}}


def _coerce(cls: type, name: str, value: Any, prefix: str) -> Any:
    default = getattr(cls(), name)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{prefix}.{name} must be true/false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float)
                                                                       and value.is_integer())):
            raise ValueError(f"{prefix}.{name} must be an integer, got {value!r}")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{prefix}.{name} must be a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{prefix}.{name} must be a string, got {value!r}")
        return value
    raise ValueError(f"{prefix}.{name}: unsupported field type {type(default).__name__}")  # pragma: no cover


def _section(cls: type, data: Any, prefix: str):
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"{prefix} must be a mapping, got {type(data).__name__}")
    names = {f.name for f in fields(cls)} - _DERIVED.get(prefix.split(".")[-1], set())
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{prefix}: unknown key(s) {unknown}; allowed: {sorted(names)}")
    kw = {k: _coerce(cls, k, v, prefix) for k, v in data.items()}
    return cls(**kw)


@dataclass(frozen=True)
class AxisConfig:
    """Validated sections of one axis (dataclass instances by section name)."""

    axis: str
    kind: str
    sections: dict

    def get(self, name: str):
        return self.sections[name]


@dataclass(frozen=True)
class ControllerConfig:
    """A named configuration: its kind and per-axis sections."""

    name: str
    kind: str
    axes: dict
    description: str = ""

    def axis(self, axis: str) -> AxisConfig:
        check_axis(axis)
        if axis not in self.axes:
            raise ValueError(f"configuration {self.name!r} has no section for axis {axis!r}")
        return self.axes[axis]


def parse_config(data: Any, source: str = "<config>") -> ControllerConfig:
    """Validate a configuration mapping (the ros__parameters content, or the whole file)."""
    if isinstance(data, dict) and len(data) == 1 and isinstance(next(iter(data.values())), dict) \
            and "ros__parameters" in next(iter(data.values())):
        data = next(iter(data.values()))["ros__parameters"]
    if not isinstance(data, dict):
        raise ValueError(f"{source}: a configuration must be a mapping")
    kind = data.get("kind")
    if kind not in KINDS:
        raise ValueError(f"{source}: kind must be one of {KINDS}, got {kind!r}")
    allowed = {"config_name", "kind", "description", "slew", "pitch"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(f"{source}: unknown top-level key(s) {unknown}; allowed: {sorted(allowed)}")
    name = data.get("config_name", Path(source).stem)
    axes = {}
    for axis in ("slew", "pitch"):
        if axis not in data:
            continue
        ad = data[axis]
        if not isinstance(ad, dict):
            raise ValueError(f"{source}: {axis} must be a mapping")
        unknown = sorted(set(ad) - set(_SECTIONS[kind]))
        if unknown:
            raise ValueError(f"{source}: {axis}: unknown section(s) {unknown} for kind {kind!r}; "
                             f"allowed: {sorted(_SECTIONS[kind])}")
        secs = {}
        for sec, cls in _SECTIONS[kind].items():
            obj = _section(cls, ad.get(sec), f"{axis}.{sec}")
            secs[sec] = obj.validate(f"{axis}.{sec}") if sec != "mpc" else obj
        if kind == "eso_mpc":
            replace(secs["mpc"], y_min=0.0, y_max=1.0).validate(f"{axis}.mpc")
        axes[axis] = AxisConfig(axis=axis, kind=kind, sections=secs)
    if not axes:
        raise ValueError(f"{source}: no axis section (slew / pitch)")
    return ControllerConfig(name=str(name), kind=kind, axes=axes,
                            description=str(data.get("description", "")))


def list_configs() -> list[str]:
    """Names of the shipped configurations."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def load_config(name_or_path: str | Path | ControllerConfig) -> ControllerConfig:
    """A shipped configuration by name (``pltv_mpc``, ...) or a YAML file path."""
    if isinstance(name_or_path, ControllerConfig):
        return name_or_path
    p = Path(name_or_path)
    if not p.suffix:
        p = CONFIG_DIR / f"{name_or_path}.yaml"
        if not p.exists():
            raise ValueError(f"unknown configuration {name_or_path!r}; shipped: {list_configs()}")
    if not p.exists():
        raise ValueError(f"configuration file not found: {p}")
    with open(p, encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    return parse_config(data, str(p))


def flatten_axis(config: ControllerConfig, axis: str) -> dict[str, Any]:
    """Flat ROS parameter names -> values of one axis, e.g. {'slew.mpc.Np': 10, ...}."""
    ac = config.axis(axis)
    out: dict[str, Any] = {}
    for sec, obj in ac.sections.items():
        skip = _DERIVED.get(sec, set())
        for f in fields(obj):
            if f.name not in skip:
                out[f"{axis}.{sec}.{f.name}"] = getattr(obj, f.name)
    return out


def config_from_parameters(params: dict[str, Any], kind: str, name: str = "ros") -> ControllerConfig:
    """Inverse of :func:`flatten_axis`: flat 'axis.section.key' parameters -> validated config."""
    data: dict[str, Any] = {"kind": kind, "config_name": name}
    for key, value in params.items():
        parts = key.split(".")
        if len(parts) != 3:
            raise ValueError(f"parameter {key!r} is not of the form <axis>.<section>.<key>")
        axis, sec, k = parts
        data.setdefault(axis, {}).setdefault(sec, {})[k] = value
    return parse_config(data, name)


def make_controller(axis: str, config: str | Path | ControllerConfig, plant_params=None,
                    period_s: float = 0.001):
    """Build the controller of ``axis`` for a configuration (name, path or parsed).

    ``plant_params``: the *nominal* PlantParams the controller's model is built from
    (default: the SPEC's). ``period_s``: control period Ts (> 0).
    """
    check_axis(axis)
    if not (isinstance(period_s, int | float) and math.isfinite(period_s) and period_s > 0):
        raise ValueError(f"period_s must be a finite period > 0 s, got {period_s!r}")
    cfg = load_config(config)
    ac = cfg.axis(axis)
    fr = ac.sections.get("friction")
    model = build_model(axis, plant_params, friction_eps=(fr.eps or None) if fr is not None else None)
    dzp = ac.get("deadzone")
    dz = DeadZoneCompensator(model.u_dz, dzp.mode, dzp.width)
    u_lim = model.u_max - (model.u_dz if dzp.mode != "off" else 0.0)
    if cfg.kind == "eso_mpc":
        mp = replace(ac.get("mpc"), u_max=u_lim, y_min=model.y_min, y_max=model.y_max).validate(f"{axis}.mpc")
        ep = ac.get("eso")
        eso = ModelESO(model, ep.w0, period_s, grid_step=ep.grid_step)
        ff = FrictionFeedforward(model, fr.mode, fr.clip_fraction)
        mpc = LTVMPC(model, mp, period_s, friction_at_state=ff.at_state)
        return EsoMpcController(model, eso, mpc, ff, dz, ac.get("standstill"), period_s)
    mon = ac.get("monitor")
    max_error = mon.max_error or 0.5 * (model.y_max - model.y_min)
    if cfg.kind == "pid":
        pp = replace(ac.get("pid"), u_max=u_lim).validate(f"{axis}.pid")
        return PIDController(pp, period_s, dz, model.u_max, max_error)
    ap = replace(ac.get("adrc"), u_max=u_lim).validate(f"{axis}.adrc")
    return ADRCController(ap, period_s, dz, model.u_max, max_error)
