"""The install tree is what ``ros2 run`` needs: for every console_scripts entry point of every
package, ament_index_python resolves ``<prefix>/lib/<pkg>/<exe>`` and it is executable;
``colcon list`` sees the six packages as ament_python.
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import (
    get_package_prefix,
    get_package_share_directory,
    get_packages_with_prefixes,
)

SRC = Path(__file__).resolve().parents[1] / "ros2_ws" / "src"
PACKAGES = ("drillarm_msgs_py", "drillarm_description", "drillarm_plant", "drillarm_control",
            "drillarm_bringup", "drillarm_sim")


def console_scripts(setup_py: Path) -> list[str]:
    """Executable names of ``entry_points={'console_scripts': [...]}`` in a setup.py (parsed, not run)."""
    tree = ast.parse(setup_py.read_text())
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "entry_points" and isinstance(node.value, ast.Dict):
            for key, value in zip(node.value.keys, node.value.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    for elt in ast.literal_eval(value):
                        names.append(elt.split("=", 1)[0].strip())
    return names


def _entry_points():
    out = []
    for pkg in PACKAGES:
        for exe in console_scripts(SRC / pkg / "setup.py"):
            out.append((pkg, exe))
    return out


def test_every_package_has_its_setup_and_is_indexed():
    indexed = get_packages_with_prefixes()
    for pkg in PACKAGES:
        assert (SRC / pkg / "setup.py").is_file() and (SRC / pkg / "package.xml").is_file()
        assert pkg in indexed, f"{pkg} not in the ament index (AMENT_PREFIX_PATH): build and source ros2_ws"
        share = Path(get_package_share_directory(pkg))
        assert (share / "package.xml").is_file()
    # the nodes of SPEC 8 and the offline tools (issue 11: in drillarm_sim) are among the entry points
    eps = set(_entry_points())
    for pkg, exe in (("drillarm_plant", "plant_node"), ("drillarm_control", "controller_node"),
                     ("drillarm_bringup", "recorder_node"), ("drillarm_sim", "simulate"),
                     ("drillarm_sim", "tune"), ("drillarm_sim", "reproduce")):
        assert (pkg, exe) in eps
    # ... and only there
    for pkg, exe in eps:
        assert exe not in ("simulate", "tune", "reproduce") or pkg == "drillarm_sim", (pkg, exe)


@pytest.mark.parametrize("pkg, exe", _entry_points())
def test_ros2_run_resolves_every_console_script(pkg, exe):
    # what `ros2 run <pkg> <exe>` does: <prefix of pkg>/lib/<pkg>/<exe>, executable
    path = Path(get_package_prefix(pkg)) / "lib" / pkg / exe
    assert path.is_file(), f"{path} missing (rebuild with colcon)"
    assert os.access(path, os.X_OK), f"{path} is not executable"
    first = path.read_text(errors="replace").splitlines()[0]
    assert first.startswith("#!") and "python" in first, first


def test_colcon_list_sees_six_ament_python_packages():
    colcon = shutil.which("colcon") or str(Path(sys.executable).with_name("colcon"))
    out = subprocess.run([colcon, "list", "--base-paths", str(SRC)], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    found = {}
    for line in out.splitlines():
        parts = line.split("\t")
        if len(parts) >= 3:
            found[parts[0]] = parts[2]
    assert set(found) == set(PACKAGES), out
    assert all(t == "(ros.ament_python)" for t in found.values()), found
