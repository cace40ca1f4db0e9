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

Inheritance: a file may say ``inherits: <base>`` inside ``ros__parameters`` and then give only
what differs; the base's mapping is deep-merged under it per axis section and key (a key of
the child replaces the base's, everything else comes from the base). ``<base>`` is a shipped
configuration name or a YAML path (relative paths from the child's folder); bases may inherit
in turn. ``kind`` may be omitted (inherited) but must not contradict the base; ``config_name``
and ``description`` are the child's own. An unknown base or a cycle raises ValueError with the
chain. So a tuned file holds only its tuned values and follows its base when that changes::

    /**:
      ros__parameters:
        config_name: pltv_mpc
        inherits: ltv_mpc
        slew: {mpc: {Np: 9, Nc: 9, Q: 1.7e+15, R: 9.5e+4, S: 1024.0}}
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
from drillarm_msgs_py import schema
from drillarm_msgs_py.schema import setting

from .adrc import ADRCController, ADRCParams
from .base import check_axis
from .deadzone import MODES as DZ_MODES
from .deadzone import DeadZoneCompensator
from .delay import DelayParams, observer_bandwidth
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
INHERITS = "inherits"
"""Top-level key (inside ros__parameters) naming the base configuration of a file."""
_TOP_LEVEL = ("config_name", "kind", "description", INHERITS, "slew", "pitch")


def _check(obj, prefix: str):
    """``obj`` checked against its schema fields (drillarm_msgs_py.schema); ValueError with ``prefix``."""
    try:
        schema.validate(obj)
    except ValueError as exc:
        raise ValueError(f"{prefix}: {exc}") from None
    return obj


@dataclass(frozen=True)
class ESOParams:
    """Observer settings (SPEC 4.1)."""

    w0: float = setting(100.0, "ESO bandwidth w0: all four poles of the discretised error dynamics at "
                        "exp(-w0 Ts) (SPEC 4.1)", unit="rad/s", range=(0.0, 1e5), open_low=True,
                        read_only=False)
    grid_step: float = setting(1e-3, "Stroke grid of the precomputed pitch discretisation of the ESO "
                               "(SPEC 4.1)", unit="m", range=(0.0, 0.1), open_low=True, read_only=False)

    def validate(self, prefix: str = "eso") -> ESOParams:
        return _check(self, prefix)


@dataclass(frozen=True)
class FrictionParamsFF:
    """Friction feedforward settings (SPEC 3)."""

    mode: str = setting("reference", "Friction feedforward: reference (at the reference velocity), state (at "
                        "the ESO state, the paper) or off (SPEC 3, 4.2)", choices=FRICTION_MODES,
                        read_only=False)
    eps: float = setting(0.0, "Regularisation velocity of sgn() in the friction model, 0 = v_f / 10 (SPEC 3)",
                         unit="rad/s or m/s", range=(0.0, 10.0), read_only=False)
    clip_fraction: float = setting(0.25, "Clip of the friction feedforward as a fraction of b u_max (SPEC 3)",
                                   unit="1", range=(0.0, 10.0), open_low=True, read_only=False)

    def validate(self, prefix: str = "friction") -> FrictionParamsFF:
        return _check(self, prefix)


@dataclass(frozen=True)
class DeadZoneParams:
    """Dead-zone compensation settings (SPEC 3, 4.2a)."""

    mode: str = setting("smooth", "Dead-zone compensation: smooth (u_dz tanh(u/width)), hard (u_dz sgn(u)) "
                        "or off (SPEC 3, 4.2a)", choices=DZ_MODES, read_only=False)
    width: float = setting(1e-4, "Smoothing width of the smooth dead-zone compensation (SPEC 4.2a)", unit="A",
                           range=(0.0, 0.1), open_low=True, read_only=False)

    def validate(self, prefix: str = "deadzone") -> DeadZoneParams:
        return _check(self, prefix)


@dataclass(frozen=True)
class MonitorParams:
    """Divergence monitor of the baselines."""

    max_error: float = setting(0.0, "Divergence monitor of the PID / ADRC baselines: |r - y| above which the "
                               "loop is flagged unstable; 0 = half the axis range (SPEC 4.4)",
                               unit="rad or m",
                               range=(0.0, 100.0), read_only=False)

    def validate(self, prefix: str = "monitor") -> MonitorParams:
        return _check(self, prefix)


_SECTIONS: dict[str, dict[str, type]] = {
    "eso_mpc": {"mpc": MPCParams, "eso": ESOParams, "friction": FrictionParamsFF, "deadzone": DeadZoneParams,
                "standstill": StandstillParams, "delay": DelayParams},
    "pid": {"pid": PIDParams, "deadzone": DeadZoneParams, "monitor": MonitorParams},
    "adrc": {"adrc": ADRCParams, "deadzone": DeadZoneParams, "monitor": MonitorParams},
}


def section_class(kind: str, section: str) -> type:
    """The schema dataclass of ``<axis>.<section>`` for a controller kind (e.g. MPCParams for mpc)."""
    if kind not in _SECTIONS or section not in _SECTIONS[kind]:
        raise ValueError(f"no section {section!r} for kind {kind!r}")
    return _SECTIONS[kind][section]


def section_names(kind: str) -> tuple[str, ...]:
    """The sections of a controller kind, e.g. ('mpc', 'eso', ...) for eso_mpc."""
    return tuple(_SECTIONS[kind])


# limits that come from the plant, not from the configuration
_DERIVED = {"mpc": {"u_max", "y_min", "y_max"}, "pid": {"u_max"}, "adrc": {"u_max"}}


def tuning_sections() -> dict[str, tuple[type, tuple[str, ...]]]:
    """Every section of every kind: name -> (schema dataclass, the fields that are tuning parameters,
    i.e. all but the limits the plant model gives). The README tables and their test use it."""
    out: dict[str, tuple[type, tuple[str, ...]]] = {}
    for secs in _SECTIONS.values():
        for sec, cls in secs.items():
            names = tuple(f.name for f in fields(cls) if f.name not in _DERIVED.get(sec, ()))
            out.setdefault(sec, (cls, names))
    return out


def _coerce(cls: type, name: str, value: Any, prefix: str) -> Any:
    """``value`` as the type of the field's default (an int stays an int, a float a float)."""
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
        try:  # int -> float; "1e-07" (PyYAML reads an exponent without a dot as a string) -> 1e-07
            return schema.coerce(cls, name, value)
        except ValueError:
            raise ValueError(f"{prefix}.{name} must be a number, got {value!r}") from None
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{prefix}.{name} must be a string, got {value!r}")
        return value
    raise ValueError(f"{prefix}.{name}: unsupported field type {type(default).__name__}")  # pragma: no cover


_REMOVED = {"z4_tau": "removed: it had no effect (SPEC 4.2a); delete the key"}
"""Settings that no longer exist, with what to do: a file that still gives one is refused with this."""


def _section(cls: type, data: Any, prefix: str):
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"{prefix} must be a mapping, got {type(data).__name__}")
    names = {f.name for f in fields(cls)} - _DERIVED.get(prefix.split(".")[-1], set())
    unknown = sorted(set(data) - names)
    for k in unknown:
        if k in _REMOVED:
            raise ValueError(f"{prefix}.{k}: {_REMOVED[k]}")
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
    inherits: str = ""
    """Base configuration the file inherited from ('' = none); informational, the axes are merged."""

    def axis(self, axis: str) -> AxisConfig:
        check_axis(axis)
        if axis not in self.axes:
            raise ValueError(f"configuration {self.name!r} has no section for axis {axis!r}")
        return self.axes[axis]


def _unwrap(data: Any) -> Any:
    """The ros__parameters body of a parameter-file mapping (or the mapping itself)."""
    if isinstance(data, dict) and len(data) == 1 and isinstance(next(iter(data.values())), dict) \
            and "ros__parameters" in next(iter(data.values())):
        return next(iter(data.values()))["ros__parameters"]
    return data


def _base_path(ref: Any, source: str) -> Path:
    """File of the base named by ``inherits: ref`` in ``source``."""
    if not isinstance(ref, str) or not ref.strip():
        raise ValueError(f"{source}: {INHERITS} must name a configuration, got {ref!r}")
    p = Path(ref)
    if not p.suffix and len(p.parts) == 1:
        path = CONFIG_DIR / f"{ref}.yaml"
        if not path.exists():
            raise ValueError(f"{source}: {INHERITS}: unknown base configuration {ref!r}; "
                             f"shipped: {list_configs()}")
        return path.resolve()
    if not p.is_absolute():
        src = Path(source)
        p = (src.parent if src.suffix else Path.cwd()) / p
    if not p.exists():
        raise ValueError(f"{source}: {INHERITS}: base configuration file not found: {p}")
    return p.resolve()


def _merge(base: dict, child: dict, source: str, base_name: str) -> dict:
    """Deep merge per axis section and key (child wins); kind must agree."""
    out = {k: v for k, v in base.items() if k in ("kind", "slew", "pitch")}
    kind = child.get("kind", base.get("kind"))
    if "kind" in child and base.get("kind") is not None and child["kind"] != base.get("kind"):
        raise ValueError(f"{source}: kind {child['kind']!r} contradicts its base {base_name!r} "
                         f"(kind {base.get('kind')!r})")
    out["kind"] = kind
    for key in ("config_name", "description"):
        if key in child:
            out[key] = child[key]
    for axis in ("slew", "pitch"):
        if axis not in child:
            continue
        ca, ba = child[axis], out.get(axis, {})
        if not isinstance(ca, dict) or not isinstance(ba, dict):
            raise ValueError(f"{source}: {axis} must be a mapping")
        merged = {sec: dict(v) if isinstance(v, dict) else v for sec, v in ba.items()}
        for sec, vals in ca.items():
            if vals is None:
                continue
            if not isinstance(vals, dict) or not isinstance(merged.get(sec, {}), dict):
                raise ValueError(f"{source}: {axis}.{sec} must be a mapping, got {type(vals).__name__}")
            merged[sec] = {**merged.get(sec, {}), **vals}
        out[axis] = merged
    return out


def resolve_inheritance(data: Any, source: str = "<config>", _chain: tuple[str, ...] = ()) -> Any:
    """The ros__parameters body of ``data`` with its ``inherits`` chain merged in (no ``inherits`` key).

    ValueError for an unknown base, a missing file, a cycle (the chain is in the message) or a
    kind that contradicts the base.
    """
    body = _unwrap(data)
    if not isinstance(body, dict) or INHERITS not in body:
        return body
    path = _base_path(body[INHERITS], source)
    chain = _chain or (str(Path(source).resolve()) if Path(source).suffix else source,)
    if str(path) in chain:
        names = " -> ".join(Path(c).stem for c in (*chain, str(path)))
        raise ValueError(f"{source}: {INHERITS} cycle: {names}")
    with open(path, encoding="utf-8") as fh:
        base_raw = yaml.safe_load(fh)
    base = resolve_inheritance(base_raw, str(path), (*chain, str(path)))
    if not isinstance(base, dict):
        raise ValueError(f"{path}: a configuration must be a mapping")
    child = {k: v for k, v in body.items() if k != INHERITS}
    merged = _merge(base, child, source, str(body[INHERITS]))
    merged.setdefault("description", "")
    merged["__inherits__"] = str(body[INHERITS])
    return merged


def parse_config(data: Any, source: str = "<config>") -> ControllerConfig:
    """Validate a configuration mapping (the ros__parameters content, or the whole file);
    an ``inherits`` key is resolved first (:func:`resolve_inheritance`)."""
    data = resolve_inheritance(data, source)
    if not isinstance(data, dict):
        raise ValueError(f"{source}: a configuration must be a mapping")
    data = dict(data)
    inherits = str(data.pop("__inherits__", ""))
    kind = data.get("kind")
    if kind not in KINDS:
        raise ValueError(f"{source}: kind must be one of {KINDS}, got {kind!r}")
    unknown = sorted(set(data) - set(_TOP_LEVEL))
    if unknown:
        raise ValueError(f"{source}: unknown top-level key(s) {unknown}; allowed: {sorted(_TOP_LEVEL)}")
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
                            description=str(data.get("description", "")), inherits=inherits)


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


def same_controllers(a: ControllerConfig, b: ControllerConfig) -> bool:
    """True when two configurations build the same controllers: the same kind and every section equal
    field by field (names and descriptions aside; a field that cannot be compared counts as
    different). controller_node keeps its running controllers on a parameter set for which this holds."""
    try:
        return bool(a.kind == b.kind and a.axes == b.axes)
    except (TypeError, ValueError):
        return False


def config_from_parameters(params: dict[str, Any], kind: str, name: str = "ros",
                           inherits: str | Path | None = None) -> ControllerConfig:
    """Inverse of :func:`flatten_axis`: flat 'axis.section.key' parameters -> validated config.

    inherits (or a flat ``inherits`` entry in ``params``): base configuration whose flat values
    are taken for every key ``params`` does not give (the node path of an inheriting file).
    """
    params = dict(params)
    inherits = inherits or params.pop(INHERITS, None) or None
    params.pop(INHERITS, None)
    flat: dict[str, Any] = {}
    if inherits:
        base = load_config(inherits)
        if base.kind != kind:
            raise ValueError(f"{name}: kind {kind!r} contradicts its base {base.name!r} (kind {base.kind!r})")
        for a in base.axes:
            flat.update(flatten_axis(base, a))
    flat.update(params)
    data: dict[str, Any] = {"kind": kind, "config_name": name}
    for key, value in flat.items():
        parts = key.split(".")
        if len(parts) != 3:
            raise ValueError(f"parameter {key!r} is not of the form <axis>.<section>.<key>")
        axis, sec, k = parts
        data.setdefault(axis, {}).setdefault(sec, {})[k] = value
    cfg = parse_config(data, name)
    return replace(cfg, inherits=str(inherits)) if inherits else cfg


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
        w0 = observer_bandwidth(ep.w0, ac.get("delay"), period_s)     # capped over a delay (SPEC 4.5-6)
        eso = ModelESO(model, w0, period_s, grid_step=ep.grid_step)
        ff = FrictionFeedforward(model, fr.mode, fr.clip_fraction)
        mpc = LTVMPC(model, mp, period_s, friction_at_state=ff.at_state)
        return EsoMpcController(model, eso, mpc, ff, dz, ac.get("standstill"), period_s,
                                delay=ac.get("delay"))
    mon = ac.get("monitor")
    max_error = mon.max_error or 0.5 * (model.y_max - model.y_min)
    if cfg.kind == "pid":
        pp = replace(ac.get("pid"), u_max=u_lim).validate(f"{axis}.pid")
        return PIDController(pp, period_s, dz, model.u_max, max_error)
    ap = replace(ac.get("adrc"), u_max=u_lim).validate(f"{axis}.adrc")
    return ADRCController(ap, period_s, dz, model.u_max, max_error)
