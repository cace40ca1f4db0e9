"""The import contract of the package split (issue 11, ``.importlinter``): the controller package
never imports the simulator, drillarm_bringup never imports drillarm_sim, drillarm_description and
drillarm_msgs_py import no other drillarm package.

- the contract holds on the installed workspace (what ``./test.sh`` runs);
- it covers every package of ``ros2_ws/src``, and each root package is importable from this
  environment and resolves to ``ros2_ws/src`` (so lint-imports reads the real sources);
- it can fail: a copy of drillarm_control with one module that imports drillarm_plant, put first
  on PYTHONPATH, breaks the first contract and lint-imports says which import.
"""
from __future__ import annotations

import configparser
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / ".importlinter"
SRC = ROOT / "ros2_ws" / "src"


def lint_imports(*args: str, env: dict | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    return subprocess.run([exe, "--no-logo", "--no-cache", str(CONFIG), *args], capture_output=True,
                          text=True, timeout=120, env=env, cwd=cwd)


def root_packages() -> list[str]:
    cp = configparser.ConfigParser()
    cp.read(CONFIG)
    return cp["importlinter"]["root_packages"].split()


def test_contract_covers_every_package_and_they_resolve_to_the_sources():
    pkgs = root_packages()
    assert sorted(pkgs) == sorted(p.name for p in SRC.iterdir() if (p / "package.xml").is_file())
    for pkg in pkgs:
        spec = importlib.util.find_spec(pkg)
        assert spec is not None and spec.origin, f"{pkg} is not importable (source scripts/bootstrap.sh)"
        assert Path(spec.origin).resolve() == (SRC / pkg / pkg / "__init__.py").resolve(), spec.origin


def test_contract_holds():
    res = lint_imports()
    assert res.returncode == 0, res.stdout + res.stderr
    assert "0 broken" in res.stdout, res.stdout
    assert "the controller package never imports the simulator KEPT" in res.stdout, res.stdout


def test_contract_fails_when_the_controller_imports_the_plant(tmp_path):
    copy = tmp_path / "drillarm_control"
    shutil.copytree(SRC / "drillarm_control" / "drillarm_control", copy,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (copy / "_contract_probe.py").write_text('"""Breaks the contract on purpose."""\n'
                                             'import drillarm_plant  # noqa: F401\n')
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
    # the copy is what is analysed
    probe = subprocess.run([sys.executable, "-c", "import drillarm_control as c; print(c.__file__)"],
                           capture_output=True, text=True, env=env, timeout=60, cwd=tmp_path)
    assert Path(probe.stdout.strip()).parent == copy, probe.stdout + probe.stderr
    res = lint_imports(env=env, cwd=tmp_path)
    assert res.returncode != 0, res.stdout
    assert "the controller package never imports the simulator BROKEN" in res.stdout, res.stdout
    assert "drillarm_control._contract_probe -> drillarm_plant" in res.stdout, res.stdout
    assert "1 broken" in res.stdout, res.stdout
