"""The README's two long commands, as written (test_readme_commands.py has the others and the helpers;
a file of their own so that pytest-xdist runs them beside the apt-section run, not after it).

- ``launch --scenario paper_slew``: exit 0, a finalised bag that follows the reference;
- ``reproduce --offline``: exit 0, one report with every table.
"""
from __future__ import annotations

import pytest
from test_readme_commands import assert_follows_paper_slew, command, run_cmd

pytestmark = [pytest.mark.timeout(1200), pytest.mark.graph, pytest.mark.slow]


def test_launch_as_written(ros_domain, tmp_path):
    from drillarm_bringup.analysis import load_run

    res = run_cmd(command(r" launch "), tmp_path, ros_domain, timeout_s=900)
    assert res.returncode == 0, (res.stdout + res.stderr)[-4000:]
    bags = sorted((tmp_path / "runs").glob("*/paper_slew_pltv_mpc_lockstep"))
    assert len(bags) == 1, list((tmp_path / "runs").rglob("*"))
    assert (bags[0].parent / "scores.json").is_file()
    run = load_run(bags[0])
    assert run.finished and run.mode == "lockstep"
    assert_follows_paper_slew(run)


def test_reproduce_offline_as_written(ros_domain, tmp_path):
    from drillarm_sim.reproduce import LABEL

    res = run_cmd(command(r" reproduce --offline$"), tmp_path, ros_domain, timeout_s=900)
    assert res.returncode == 0, (res.stdout + res.stderr)[-4000:]
    reports = list((tmp_path / "runs").glob("reproduce-*/report.md"))
    assert len(reports) == 1
    text = reports[0].read_text()
    assert all(label in text for label in LABEL.values())
