"""Parameter schemas: a setting's type, default, unit, range and description, declared once.

A parameter group is a frozen dataclass whose fields are made with :func:`setting` (the way
ros2_controllers' generate_parameter_library YAML declares parameters, in Python). From it
derive:

- validation (:func:`validate`: type, finite, range, choices; the error names the parameter);
- coercion from YAML / parameter values (:func:`coerce`: an int where a float is declared is
  taken, ``"1e-07"`` strings as PyYAML 1.1 reads them are parsed);
- the ROS ``ParameterDescriptor`` with description, unit, range and read-only flag
  (:func:`descriptor`; ``node_support.declare_group`` declares a whole group);
- the README's parameter tables (:func:`markdown_table`).

Pure Python; rcl_interfaces is imported only by :func:`descriptor`.
"""
from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Mapping
from dataclasses import MISSING, Field, dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any, get_type_hints


@dataclass(frozen=True)
class Spec:
    """What a setting is (the metadata of one dataclass field)."""

    description: str
    unit: str = ""
    range: tuple[float, float] | None = None
    """Closed range [lo, hi] for numbers (None = any finite value)."""
    choices: tuple[str, ...] = ()
    read_only: bool = True
    """Cannot change at run time (the node refuses a set)."""
    open_low: bool = False
    """The lower end of ``range`` is excluded (value > lo). A ROS range is closed: the descriptor
    gives [lo, hi] and the description says "> lo"; :func:`validate` refuses lo itself."""

    def range_text(self) -> str:
        """The range as the README and the descriptions show it, e.g. ``0 .. 1`` or ``> 0 .. 1``."""
        if self.range is None:
            return ""
        lo, hi = self.range
        return f"{'> ' if self.open_low else ''}{lo:g} .. {hi:g}"


def setting(default: Any, description: str, *, unit: str = "", range: tuple[float, float] | None = None,
            choices: tuple[str, ...] = (), read_only: bool = True, open_low: bool = False) -> Any:
    """A dataclass field with its :class:`Spec` (see the module docstring)."""
    spec = Spec(description, unit, range, tuple(choices), read_only, open_low)
    if isinstance(default, list | dict):
        raise TypeError("use a tuple for a sequence default")
    return field(default=default, metadata={"spec": spec})


def spec_of(f: Field) -> Spec:
    """The Spec of a field made with :func:`setting`."""
    return f.metadata["spec"]


@functools.cache
def _types(cls) -> Mapping[str, type]:
    # cached: get_type_hints evaluates every annotation string anew, and a node start-up coerces
    # hundreds of values (seconds of CPU for a new controller next to a busy real-time plant);
    # read-only, since every caller shares it
    return MappingProxyType(get_type_hints(cls))


def coerce(cls, name: str, value: Any) -> Any:
    """``value`` as the declared type of ``cls.<name>`` (ValueError naming the field otherwise)."""
    typ = _types(cls)[name]
    if typ is bool:
        if isinstance(value, bool):
            return value
        raise ValueError(f"{name} must be true or false, got {value!r}")
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ValueError(f"{name} must be an integer, got {value!r}")
        return int(value)
    if typ is float:
        if isinstance(value, str):
            try:
                value = float(value)   # "1e-07": PyYAML reads an exponent without a dot as a string
            except ValueError:
                raise ValueError(f"{name} must be a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"{name} must be a number, got {value!r}")
        return float(value)
    if typ is str:
        if not isinstance(value, str):
            raise ValueError(f"{name} must be a string, got {value!r}")
        return value
    if typ == tuple[str, ...]:
        if not isinstance(value, list | tuple) or any(not isinstance(v, str) for v in value):
            raise ValueError(f"{name} must be a list of strings, got {value!r}")
        return tuple(value)
    if typ == tuple[int, ...]:
        if not isinstance(value, list | tuple) or any(isinstance(v, bool) or not isinstance(v, int)
                                                      for v in value):
            raise ValueError(f"{name} must be a list of integers, got {value!r}")
        return tuple(int(v) for v in value)
    raise TypeError(f"{cls.__name__}.{name}: type {typ!r} is not supported by the schema")


def check(cls, name: str, v: Any) -> None:
    """Check one value of ``cls.<name>`` against its type and Spec (finite, range, choices);
    ValueError names the field and the allowed values."""
    spec = spec_of(next(f for f in fields(cls) if f.name == name))
    coerce(cls, name, v)
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    if spec.range is not None and isinstance(v, numbers.Real) and not isinstance(v, bool):
        lo, hi = spec.range
        if not (lo < v if spec.open_low else lo <= v) or not v <= hi:
            raise ValueError(f"{name} must be in {'(' if spec.open_low else '['}{lo:g}, {hi:g}]"
                             f"{' ' + spec.unit if spec.unit else ''}, "
                             f"got {v!r}")
    if spec.choices and v not in spec.choices:
        raise ValueError(f"{name} must be one of {', '.join(spec.choices)}, got {v!r}")


def validate(obj, names=None) -> None:
    """Check every field of ``obj`` (or those in ``names``) against its Spec (:func:`check`);
    ValueError names the first bad one."""
    for f in fields(obj):
        if names is None or f.name in names:
            check(type(obj), f.name, getattr(obj, f.name))


def build(cls, values: dict[str, Any], defaults=None):
    """An instance of ``cls`` from ``values`` (coerced, validated); missing keys from ``defaults``
    (an instance) or the field defaults; an unknown key is a ValueError."""
    unknown = sorted(set(values) - {f.name for f in fields(cls)})
    if unknown:
        raise ValueError(f"unknown setting {unknown[0]!r} (known: {', '.join(f.name for f in fields(cls))})")
    base = defaults if defaults is not None else cls()
    obj = replace(base, **{k: coerce(cls, k, v) for k, v in values.items()})
    validate(obj)
    return obj


def default_of(f: Field) -> Any:
    return f.default if f.default is not MISSING else f.default_factory()


def descriptor(cls, name: str, full_name: str | None = None):
    """The rcl_interfaces ParameterDescriptor of ``cls.<name>``: fixed type, description with the
    unit, range, choices, read-only flag."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    f = next(f for f in fields(cls) if f.name == name)
    spec = spec_of(f)
    typ = _types(cls)[name]
    text = spec.description + (f" [{spec.unit}]" if spec.unit else "") + (
        f" (> {spec.range[0]:g})" if spec.open_low and spec.range is not None else "")
    d = ParameterDescriptor(name=full_name or name, description=text, read_only=spec.read_only,
                            dynamic_typing=False)
    d.type = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
              float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
              tuple[str, ...]: ParameterType.PARAMETER_STRING_ARRAY}.get(
        typ, ParameterType.PARAMETER_INTEGER_ARRAY)
    if spec.range is not None:
        lo, hi = spec.range
        if typ is int:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    return d


def markdown_table(cls, prefix: str = "", defaults=None, names=None) -> str:
    """The README table of a group: parameter, type, default, unit, range, run-time change, description
    (the fields in ``names`` only, if given)."""
    base = defaults if defaults is not None else cls()
    types = _types(cls)
    rows = ["| parameter | type | default | unit | range | set at run time | description |",
            "|---|---|---|---|---|---|---|"]
    for f in fields(cls):
        if names is not None and f.name not in names:
            continue
        spec = spec_of(f)
        typ = types[f.name]
        tname = {tuple[int, ...]: "int[]", tuple[str, ...]: "string[]"}.get(typ) or typ.__name__
        v = getattr(base, f.name)
        shown = f"{v:g}" if isinstance(v, float) else (str(v).lower() if isinstance(v, bool) else repr(v)
                                                        if isinstance(v, str) else str(list(v))
                                                        if isinstance(v, tuple) else str(v))
        rng = spec.range_text() if spec.range is not None else " / ".join(spec.choices)
        rows.append(f"| `{prefix}{f.name}` | {tname} | {shown} | {spec.unit} | {rng} | "
                    f"{'no' if spec.read_only else 'yes'} | {spec.description.replace('|', chr(92) + '|')} |")
    return "\n".join(rows)
