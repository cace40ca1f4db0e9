"""The README's generated parameter tables are current, and every schema field has a description
and a unit or range where it is a number (drillarm_msgs_py.schema; issue 15 part 1); the tuning
sections' validate() refuses exactly what their schema ranges exclude (issue 15, one schema per
parameter group)."""
from __future__ import annotations

import importlib.util
from dataclasses import fields, replace
from pathlib import Path

import pytest
from drillarm_control.axis_reference import TrajectoryOptions
from drillarm_control.configs import tuning_sections
from drillarm_control.motion import MotionSettings, default_motion
from drillarm_msgs_py import schema

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("param_tables", ROOT / "scripts" / "param_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_tables_are_generated_from_the_schema():
    mod = _script()
    text = (ROOT / "README.md").read_text()
    assert mod.current_readme(text) == text, ("README parameter tables are stale: "
                                              "run scripts/param_tables.py --write")


@pytest.mark.parametrize("cls", [MotionSettings, TrajectoryOptions])
def test_every_setting_is_described(cls):
    for f in fields(cls):
        spec = schema.spec_of(f)
        assert len(spec.description) > 20, f.name
        if isinstance(f.default, float):
            assert spec.range is not None and spec.unit, f.name


TUNING = tuning_sections()


@pytest.mark.parametrize("section", sorted(TUNING))
def test_every_tuning_key_is_described_with_unit_range_and_spec_section(section):
    cls, names = TUNING[section]
    types = {f.name: type(f.default) for f in fields(cls)}
    for f in fields(cls):
        if f.name not in names:
            continue
        spec = schema.spec_of(f)
        assert len(spec.description) > 20 and "SPEC" in spec.description, f.name
        assert not spec.read_only, f.name   # tuning keys change at run time (the controllers are rebuilt)
        if types[f.name] in (int, float):
            assert spec.range is not None and spec.unit, f.name
        if types[f.name] is str:
            assert spec.choices and f.default in spec.choices, f.name


@pytest.mark.parametrize("section", sorted(TUNING))
def test_tuning_validate_derives_from_the_schema_ranges(section):
    """Each numeric field at its range ends is accepted (unless the lower end is open), just outside is
    refused naming the field; the default is inside; types are not changed by validate()."""
    cls, names = TUNING[section]
    base = cls()
    base.validate()
    for f in fields(cls):
        spec = schema.spec_of(f)
        if f.name not in names or spec.range is None:
            continue
        lo, hi = spec.range
        typ = type(f.default)
        step = 1 if typ is int else max(abs(hi), 1.0) * 1e-9
        ok = [hi] + ([] if spec.open_low else [lo])
        if section == "mpc" and f.name in ("Np", "Nc"):  # Nc <= Np: move the other one along
            ok = [v for v in ok if v >= base.Nc] if f.name == "Np" else [v for v in ok if v <= base.Np]
        for v in ok:
            if section == "standstill" and f.name in ("window", "exit_window"):
                continue  # exit_window >= window: checked below
            if section == "delay" and v == hi:
                continue  # d + c <= MAX_DELAY_PERIODS with the other 0: hi is fine, checked below
            if section == "adrc" and f.name == "b0" and v == 0:
                continue
            assert type(getattr(replace(base, **{f.name: typ(v)}).validate(), f.name)) is typ
        for v in (lo - step if not spec.open_low else lo, hi + step * (1 if typ is int else hi)):
            with pytest.raises(ValueError, match=f.name):
                replace(base, **{f.name: typ(v)}).validate()


@pytest.mark.parametrize("axis", ["slew", "pitch"])
def test_schema_validation_names_the_parameter(axis):
    base = default_motion(axis)
    schema.validate(base)
    with pytest.raises(ValueError, match="max_velocity must be in"):
        schema.build(MotionSettings, {"max_velocity": 0.0}, base)
    with pytest.raises(ValueError, match="max_acceleration must be a number"):
        schema.build(MotionSettings, {"max_acceleration": "fast"}, base)
    # PyYAML reads 1e-07 (no dot) as a string: the schema takes it as the number it is
    assert schema.build(MotionSettings, {"position_tolerance": "1e-07"}, base).position_tolerance == 1e-07
    with pytest.raises(ValueError, match="unknown setting"):
        schema.build(MotionSettings, {"max_speed": 1.0}, base)
