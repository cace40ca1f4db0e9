"""Lockstep throughput of plant_node + controller_node over DDS (periods per wall second).

    source scripts/bootstrap.sh
    ROS_DOMAIN_ID=17 python scripts/bench_lockstep.py [--duration 5] [--repeat 2]

Runs each case as two real node processes (the executables ``ros2 run`` would start) and
reads the rate the plant logs at the end of the run (periods / wall time from the first
sample to the last, start-up excluded). Nothing else subscribes, so this is the graph's own
speed; a recorder adds its share. Machine load changes the numbers: run it more than once.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from ament_index_python.packages import get_package_prefix
from drillarm_plant.scenarios import load_scenario

CASES = [("paper_slew", "pltv_mpc", "slew"), ("paper_pitch", "pltv_mpc", "pitch"),
         ("bolt_pattern", "pltv_mpc", "slew + pitch"), ("bolt_pattern", "pid", "slew + pitch")]


def exe(pkg: str, name: str) -> str:
    return str(Path(get_package_prefix(pkg)) / "lib" / pkg / name)


def run_case(scenario: str, controller: str, duration: float) -> tuple[float, float]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    with tempfile.TemporaryDirectory() as tmp:
        clog, plog = open(Path(tmp) / "c.log", "w+"), open(Path(tmp) / "p.log", "w+")
        axes = "[" + ",".join(load_scenario(scenario).axes) + "]"
        ctrl = subprocess.Popen([exe("drillarm_control", "controller_node"), "--ros-args", "-p",
                                 f"axes:={axes}", "-p", "await_trajectory:=true",
                                 "-p", "trajectory.allow_steps:=true",
                                 "-p", f"controller:={controller}"],
                                env=env, stdout=clog, stderr=subprocess.STDOUT)
        plant = subprocess.Popen([exe("drillarm_plant", "plant_node"), "--ros-args",
                                  "-p", f"scenario:={scenario}", "-p", f"duration_s:={duration}",
                                  "-p", "exit_at_end:=true", "-p", "lockstep_timeout_s:=30.0"],
                                 env=env, stdout=plog, stderr=subprocess.STDOUT)
        try:
            plant.wait(timeout=600)
        finally:
            for p in (plant, ctrl):
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
                    try:
                        p.wait(timeout=15)
                    except subprocess.TimeoutExpired:
                        p.kill()
        plog.seek(0)
        text = plog.read()
    m = re.search(r"\(([\d.]+) periods/s.*waiting ([\d.]+) s", text)
    if plant.returncode != 0 or not m:
        raise RuntimeError(f"run failed (exit {plant.returncode}):\n{text[-2000:]}")
    return float(m.group(1)), float(m.group(2))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    if "ROS_DOMAIN_ID" not in os.environ:
        print("set ROS_DOMAIN_ID (a domain nobody else uses)", file=sys.stderr)
        return 2
    print("| scenario | controller | axes | periods/s (x real time) | plant waiting for commands |")
    print("|---|---|---|---|---|")
    for scenario, controller, axes in CASES:
        for _ in range(args.repeat):
            rate, waiting = run_case(scenario, controller, args.duration)
            wall = args.duration / (rate * 1e-3) if rate > 0 else float("nan")
            print(f"| {scenario} | {controller} | {axes} | {rate:.0f} ({rate / 1000:.2f}x) | "
                  f"{waiting:.2f} s of {wall:.2f} s |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
