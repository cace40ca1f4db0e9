"""Helpers of the fault-injection suite (test/test_faults_*.py): the real graph as processes,
short test scenarios, bag read-back and the figure report.

- :func:`write_scenario`: short scenarios (YAML in the test's tmp folder, loaded by plant and
  controller exactly like the shipped ones) that move both axes early, so a fault can hit
  the arm in motion.
- :class:`Run`: plant_node, controller_node and recorder_node started as ``ros2 run`` would
  start them (:class:`rosgraph.NodeProcess`, leased ROS_DOMAIN_ID), killed or restarted one
  by one; the bag is read back with :func:`drillarm_bringup.analysis.load_run`.
- :func:`record_figure`: every measured figure goes to one JSON file (``$DRILLARM_FAULT_REPORT``,
  else ``<tmp>/drillarm_fault_report.json``), keyed by fault, and is printed, so the README
  table "fault | what happens | measured" can be written from a run.

Nothing here asserts a wall-clock time: timeouts are generous, figures are measured.
"""
from __future__ import annotations

import fcntl
import json
import math
import os
import re
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rosgraph
import yaml

REPORT_ENV = "DRILLARM_FAULT_REPORT"
PERIOD_NS = 1_000_000
U_MAX = 0.020
"""Valve current limit, A (SPEC 1)."""
DU_MAX = 0.005
"""Current change limit per period, A (SPEC 4.2)."""

# Both axes move early: slew 0.40 -> 0.65 rad and pitch 0.040 -> 0.100 m on [0.5, 3.0] s
# (quintic; peak speeds 0.19 rad/s and 0.045 m/s at 1.75 s, inside what full current gives),
# with the bolt_pattern loads (drill feed reaction) from 0.2 s.
FAULT_MOVE = {
    "name": "fault_move",
    "description": "fault tests: both axes move on [0.5, 3.0] s, loads from 0.2 s",
    "duration_s": 4.0,
    "axes": {
        "slew": {"initial": 0.40, "moves": [{"t0": 0.5, "t1": 3.0, "to": 0.65}],
                 "load": [{"kind": "step", "t": 0.2, "amplitude": 1500.0}]},
        "pitch": {"initial": 0.040, "moves": [{"t0": 0.5, "t1": 3.0, "to": 0.100}],
                  "load": [{"kind": "step", "t": 0.2, "amplitude": 800.0}]},
    },
}
MID_MOVE_S = 1.75
"""Time of peak speed in FAULT_MOVE, s."""
RUNAWAY_BOUND = {a: 0.1 * abs(ax["moves"][-1]["to"] - ax["initial"]) for a, ax in FAULT_MOVE["axes"].items()}
"""No runaway: |r - y| below a tenth of FAULT_MOVE's move (0.025 rad, 0.006 m). An axis whose loop is
lost (valve centred, or a controller that stopped answering) ends the move half a move or more off the
reference; one that keeps a jitter-driven limit cycle on a loaded machine (a few mrad / a few 0.1 mm
peak, SPEC 9.2) stays well inside. What holds on any scheduler, so the realtime tests assert it;
whether the axis settles is reported (tracking quality on the wall clock is a benchmark figure)."""


def write_scenario(folder: Path, base: Mapping[str, Any] = FAULT_MOVE, **changes: Any) -> Path:
    """``base`` with top-level ``changes`` as ``<folder>/<name>.yaml``; returns the path."""
    data = {**base, **changes}
    path = Path(folder) / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# --- the figure report ------------------------------------------------------------------------
def report_path() -> Path:
    p = os.environ.get(REPORT_ENV)
    return Path(p) if p else Path(tempfile.gettempdir()) / "drillarm_fault_report.json"


def _clean(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return f if math.isfinite(f) else repr(f)
    if isinstance(o, np.integer):
        return int(o)
    return o


def record_figure(key: str, fault: str, what_happens: str, measured: Mapping[str, Any]) -> None:
    """Add (or replace) one row of the fault report and print it."""
    row = {"fault": fault, "what_happens": what_happens, "measured": _clean(dict(measured))}
    path = report_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:  # several pytest processes may write
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            data = json.loads(path.read_text()) if path.exists() else {}
        except ValueError:
            data = {}
        data[key] = row
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, path)
    print(f"\n[fault report] {key}: {fault} | {what_happens} | {json.dumps(row['measured'])} -> {path}")


# --- the graph ---------------------------------------------------------------------------------
# The fault runs use the paper's optimum set: the PSO-tuned pltv_mpc (slew Np 19 / Nc 13, pitch Np 15 /
# Nc 13) costs about 2x per QP step, and under load its tail did not fit a 1 kHz realtime loop in
# Python on this 2-core machine (the previous tuned set: command latency grew to ~0.6 s). Open issue.
FAULT_CONTROLLER = "pltv_mpc_paper"


class Run:
    """One graph run on ``domain``: nodes as subprocesses with their logs in ``folder``."""

    def __init__(self, domain: int, folder: Path, scenario: str | Path, mode: str = "lockstep",
                 controller: str = FAULT_CONTROLLER):
        self.domain, self.folder = domain, Path(folder)
        self.scenario, self.mode, self.controller = str(scenario), mode, controller
        self.out_dir = self.folder / "bags"
        self.procs: dict[str, rosgraph.NodeProcess] = {}
        self._n = 0

    def _start(self, key: str, package: str, exe: str, params: dict, remaps: Sequence[str] = (),
               node_name: str | None = None) -> rosgraph.NodeProcess:
        self._n += 1
        extra: list[str] = []
        for r in remaps:
            extra += ["-r", r]
        p = rosgraph.NodeProcess(package, exe, self.domain, params=params, node_name=node_name,
                                 log_path=self.folder / f"{self._n:02d}_{key}.log", extra_args=extra)
        self.procs[key] = p
        return p

    def start_recorder(self, name: str = "bag", key: str = "recorder", **params: Any) -> rosgraph.NodeProcess:
        from drillarm_plant.scenarios import load_scenario

        axes = list(load_scenario(self.scenario).axes)
        p = {"out_dir": str(self.out_dir), "name": name, "axes": axes, "scenario": self.scenario,
             "controller": self.controller, "mode": self.mode, **params}
        return self._start(key, "drillarm_bringup", "recorder_node", p,
                           node_name=f"recorder_{key}")

    def start_controller(self, key: str = "controller", remaps: Sequence[str] = (),
                         **params: Any) -> rosgraph.NodeProcess:
        from drillarm_bringup.launcher import scenario_controller_params

        p = {**scenario_controller_params(self.scenario), "controller": self.controller,
             "clock_mode": self.mode,
             "wait_for_subscribers": 1, **params}  # the recorder
        return self._start(key, "drillarm_control", "controller_node", p, remaps)

    def start_plant(self, key: str = "plant", remaps: Sequence[str] = (),
                    **params: Any) -> rosgraph.NodeProcess:
        p = {"scenario": self.scenario, "clock_mode": self.mode, "exit_at_end": True,
             "wait_for_subscribers": 2, "wait_for_truth_subscribers": 1, **params}
        return self._start(key, "drillarm_plant", "plant_node", p, remaps)

    def wait_started(self, key: str = "plant", timeout_s: float = 180.0) -> float:
        """Until the plant logs its start; returns time.time() of that moment (approximately)."""
        p = self.procs[key]
        assert p.wait_for_output(r"graph ready: \w+ run started", timeout_s), self.logs()
        return time.time()

    def wait_exit(self, key: str = "plant", timeout_s: float = 300.0) -> int:
        rc = self.procs[key].wait(timeout_s)
        assert rc is not None, f"{key} still running after {timeout_s} s\n{self.logs()}"
        return rc

    def stop_all(self) -> None:
        for key in ("controller", "plant"):
            if key in self.procs:
                self.procs[key].stop()
        for k, p in self.procs.items():
            if k not in ("controller", "plant"):
                p.stop()

    def bag(self, name: str = "bag") -> Path:
        return self.out_dir / name

    def logs(self, chars: int = 4000) -> str:
        return "\n".join(f"----- {p.log_path.name} (exit {p.returncode}) -----\n{p.output()[-chars:]}"
                         for p in self.procs.values())


def wait_for_graph(graph: rosgraph.Graph, topics_subs: Sequence[str] = (), topics_pubs: Sequence[str] = (),
                   alive: Sequence[rosgraph.NodeProcess] = (), timeout_s: float = 180.0) -> None:
    """Until every topic of ``topics_subs`` has a subscriber and every one of ``topics_pubs`` a publisher."""
    if topics_subs:
        assert graph.wait_for_subscribers(topics_subs, 1, timeout_s, alive), f"no subscriber on {topics_subs}"
    if topics_pubs:
        assert graph.wait_for_publishers(topics_pubs, 1, timeout_s, alive), f"no publisher on {topics_pubs}"


# --- bag read-back ------------------------------------------------------------------------------
def log_time(output: str, text: str = "") -> float | None:
    """The wall time (s) of the first line of a node log whose message starts with ``text``."""
    m = re.search(r"\[(\d+\.\d+)\] \[[^\]]+\]: " + re.escape(text), output)
    return float(m.group(1)) if m else None


def load(bag: Path):
    """``analysis.load_run`` of a bag (finished or not)."""
    from drillarm_bringup.analysis import load_run

    return load_run(bag)


def raw_series(bag: Path, topic: str) -> tuple[np.ndarray, np.ndarray, list]:
    """(stamps ns, receive times ns, decoded messages) of one topic, in file order."""
    from drillarm_bringup import analysis
    from drillarm_bringup import bag as baglib

    mcaps = baglib.mcap_files(bag)
    store = analysis._typestore(mcaps)
    st, rc, msgs = [], [], []
    for m in baglib.iter_raw(bag, topics=[topic], log_time_order=False):
        msg = store.deserialize_cdr(m.data, m.type)
        msgs.append(msg)
        st.append(analysis._stamp_ns(msg))
        rc.append(m.log_time_ns)
    return np.asarray(st, dtype=np.int64), np.asarray(rc, dtype=np.int64), msgs


def diag_values(bag: Path, status_name: str) -> list[tuple[int, str, dict[str, str], int]]:
    """(level, message, values, receive time ns) of every /diagnostics status ``status_name``."""
    _, rc, msgs = raw_series(bag, "/diagnostics")
    out = []
    for arr, t in zip(msgs, rc, strict=True):
        for s in arr.status:
            if s.name == status_name:
                level = s.level if isinstance(s.level, int) else int.from_bytes(s.level, "little")
                out.append((int(level), s.message, {kv.key: kv.value for kv in s.values}, int(t)))
    return out


MAX_MISS_SHARE = 0.25
"""Tracking is judged in real time only where the controller missed at most this share of its deadlines
(SPEC 9.2). Its misses are almost all skipped samples, so a share s means it commanded at (1 - s) kHz,
each command held 1 / (1 - s) periods, while its model assumes one: the loop leaves its design as s grows,
and the error it makes by itself takes over the runaway bound (README "The realtime loop" has the
measured relation). 25 % is the upper end of the normal jitter on a loaded machine (README)."""


def realtime_shortfall(bag: Path, axes) -> str:
    """'' when the controller kept up with the realtime loop (SPEC 9.2), else why not (its own
    /diagnostics: deadline misses of the samples it saw). Tracking assertions of a realtime test
    presuppose a machine that runs the loop; safety is asserted whatever this says."""
    last = {}
    for a in axes:
        vals = diag_values(bag, f"controller_node/{a}")
        if not vals:
            return f"{a}: no controller diagnostics in the bag"
        last[a] = vals[-1][2]
    return shortfall_of(last)


def shortfall_of(last: Mapping[str, Mapping[str, str]], max_share: float = MAX_MISS_SHARE) -> str:
    """The verdict of :func:`realtime_shortfall` from the controller's last diagnostics values per axis
    (``max_share``: the largest share of missed deadlines that still counts as running the loop)."""
    worst = []
    for a, v in last.items():
        seen = int(v.get("steps", 0)) + int(v.get("skipped_samples", 0))
        share = int(v.get("deadline_misses", 0)) / max(seen, 1)
        if share > max_share:
            worst.append(f"{a} {100 * share:.0f} % of {seen} samples")
    return ("the controller missed the deadline of " + ", ".join(worst) + ": this machine did not run the "
            "1 kHz loop in real time, tracking not judged (safety asserted)") if worst else ""


def last_diag(bag: Path, status_name: str) -> dict[str, str]:
    vals = diag_values(bag, status_name)
    assert vals, f"no /diagnostics status {status_name!r} in {bag}"
    return vals[-1][2]


def first_at_rest(v: np.ndarray, i0: int, v_eps: float, hold: int = 100) -> int | None:
    """First index >= i0 from which |v| stays below ``v_eps`` for ``hold`` samples."""
    small = np.abs(v) < v_eps
    run = 0
    for i in range(i0, v.size):
        run = run + 1 if small[i] else 0
        if run >= hold:
            return i - hold + 1
    return None


# --- the README table ------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return "; ".join(_fmt(x) for x in v)
    return str(v)


def table(path: Path | None = None) -> str:
    """The report as the markdown table "fault | what happens | measured"."""
    data = json.loads(Path(path or report_path()).read_text())
    rows = ["| fault | what happens | measured |", "|---|---|---|"]
    for key in sorted(data):
        r = data[key]
        rows.append(f"| {r['fault']} | {r['what_happens']} | {_fmt(r['measured'])} |")
    return "\n".join(rows)


if __name__ == "__main__":  # python test/faultkit.py [report.json]: print the table
    import sys

    print(table(Path(sys.argv[1]) if len(sys.argv) > 1 else None))
