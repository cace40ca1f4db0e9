"""The README's parameter tables, generated from the schema dataclasses (drillarm_msgs_py.schema).

``python scripts/param_tables.py`` prints them; ``--write`` puts them into README.md between the
``param-tables`` markers. test/test_param_tables.py fails when the README is not current.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from drillarm_control.axis_reference import TrajectoryOptions
from drillarm_control.configs import KINDS, section_names, tuning_sections
from drillarm_control.motion import MotionSettings, default_motion
from drillarm_msgs_py.schema import markdown_table
from drillarm_plant.node_settings import PlantOverrides, PlantRunSettings, SensorSilenceFault
from drillarm_plant.sensors import SensorParams

README = Path(__file__).resolve().parents[1] / "README.md"
BEGIN, END = "<!-- param-tables:begin -->", "<!-- param-tables:end -->"
PLANT_BEGIN, PLANT_END = "<!-- param-tables-plant:begin -->", "<!-- param-tables-plant:end -->"


def plant_tables() -> str:
    """plant_node's parameter groups (drillarm_plant.node_settings, drillarm_plant.sensors)."""
    return "\n\n".join([
        "`plant_node`, the run:\n\n" + markdown_table(PlantRunSettings),
        "`plant_node`, sensors (the default column is the ideal sensor; a scenario gives its own "
        "values, e.g. `bolt_pattern`):\n\n" + markdown_table(SensorParams, "sensors."),
        "`plant_node`, plant (scale factors: the scenario's; physical values: drillarm_description's "
        "nominal plant):\n\n" + markdown_table(PlantOverrides, "plant."),
        "`plant_node`, fault injection (off by default):\n\n"
        + markdown_table(SensorSilenceFault, "fault.sensor_silence.")])


def tables() -> str:
    parts = []
    for axis in ("slew", "pitch"):
        parts.append(f"`controller_node`, {axis} motion (defaults of this axis):\n\n"
                     + markdown_table(MotionSettings, f"{axis}.motion.", default_motion(axis)))
    parts.append("`controller_node`, trajectories (both axes):\n\n"
                 + markdown_table(TrajectoryOptions, "trajectory."))
    kinds = {}
    for kind in KINDS:
        for sec in section_names(kind):
            kinds.setdefault(sec, []).append(kind)
    for sec, (cls, names) in tuning_sections().items():
        parts.append(f"`controller_node`, tuning keys `<axis>.{sec}.*` (`{cls.__name__}`; kind "
                     f"{', '.join(kinds[sec])}; the default column is the dataclass default, a "
                     "configuration gives its own values):\n\n"
                     + markdown_table(cls, f"<axis>.{sec}.", names=names))
    return "\n\n".join(parts)


def current_readme(text: str) -> str:
    """``text`` with the generated tables between each pair of markers."""
    for begin, end, make in ((PLANT_BEGIN, PLANT_END, plant_tables), (BEGIN, END, tables)):
        block = f"{begin}\n{make()}\n{end}"
        text, n = re.subn(re.escape(begin) + r".*?" + re.escape(end), lambda _, b=block: b, text, flags=re.S)
        if n != 1:
            raise SystemExit(f"README.md must hold the markers {begin} ... {end} exactly once")
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="update README.md in place")
    args = ap.parse_args(argv)
    if args.write:
        README.write_text(current_readme(README.read_text()))
    else:
        print(plant_tables() + "\n\n" + tables())
    return 0


if __name__ == "__main__":
    sys.exit(main())
