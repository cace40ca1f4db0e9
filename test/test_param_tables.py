"""The README's generated parameter tables are current, and every schema field has a description
and a unit or range where it is a number (drillarm_msgs_py.schema; issue 15 part 1)."""
from __future__ import annotations

import importlib.util
from dataclasses import fields
from pathlib import Path

import pytest
from drillarm_control.axis_reference import TrajectoryOptions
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
