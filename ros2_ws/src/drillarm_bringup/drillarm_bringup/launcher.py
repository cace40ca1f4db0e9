"""The drillarm launcher: run plant, controller and recorder for scenarios, then score them.

``./run.sh`` calls this; it is also ``ros2 run drillarm_bringup launch``::

    launch [--scenario S ...] [--controller NAME] [--mode lockstep|realtime]
           [--layout composed|composed_control|processes] [--out DIR]

For each scenario it starts ``recorder_node``, ``controller_node`` and ``plant_node`` (the
plant waits in lockstep until controller and recorder subscribe, so no sample is lost),
shows progress (simulated time and real-time factor), and stops them at the scenario's
end: the plant exits by itself, then the controller and recorder get SIGINT (the recorder
finalises the bag). When a node dies early, plant and recorder keep running for a grace
period so the bag shows the response, then everything stops and the launcher exits
non-zero. Finally the bag analysis writes ``scores.json``, ``report.md`` and the plots
into the output folder and prints the table.

Process layout (``--layout``, SPEC 8.1): ``processes`` runs each node in its own process
(what a robot runs; the default in realtime); ``composed`` runs all three in one process and
one executor (``drillarm_bringup compose``; the default in lockstep, several times faster
since no message needs a cross-process wake-up); ``composed_control`` runs plant and
controller in one process and the recorder in its own (realtime measurements of the control
loop without the recorder in its executor). Every layout uses the same node classes with the
same names, parameters and topics: the bags hold the same messages.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from drillarm_msgs_py import realtime
from drillarm_plant.scenarios import list_scenarios, load_scenario

from .graph import ComposedProcess, NodeProcess, wait_any_exit

MODES = ("lockstep", "realtime")
DEFAULT_SCENARIOS = ("paper_slew", "paper_pitch")
LAYOUTS: dict[str, tuple[tuple[str, ...], ...]] = {
    "composed": (("recorder", "controller", "plant"),),
    "composed_control": (("recorder",), ("controller", "plant")),
    "processes": (("recorder",), ("controller",), ("plant",)),
}
"""Process layout -> the processes in start order, each the nodes it runs (in build order)."""


def default_layout(mode: str) -> str:
    """composed in lockstep (speed), processes in realtime (what a robot runs)."""
    return "composed" if mode == "lockstep" else "processes"


class LaunchError(RuntimeError):
    """A node died or the run could not complete; the message says which and why."""


@dataclass
class RunSpec:
    """One graph run. ``period_s`` is the control period (s); ``grace_s`` how long plant and
    recorder keep running after another node dies (s; in lockstep counted from the plant's
    lockstep timeout, see ``grace_period``)."""

    scenario: str
    controller: str = "pltv_mpc"
    mode: str = "lockstep"
    out_dir: Path = Path("runs")
    period_s: float = 0.001
    grace_s: float = 2.0
    params_files: list[Path] = field(default_factory=list)
    plant_params: dict[str, object] = field(default_factory=dict)
    controller_params: dict[str, object] = field(default_factory=dict)
    recorder_params: dict[str, object] = field(default_factory=dict)
    progress: bool = True
    layout: str | None = None
    """Process layout (``LAYOUTS``); None: ``default_layout(mode)``."""
    compose_args: list[str] = field(default_factory=list)
    """Extra options of the composed processes (tests: ``--fault-raise NODE@T``)."""

    @property
    def process_layout(self) -> str:
        layout = self.layout or default_layout(self.mode)
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
        return layout

    @property
    def bag_name(self) -> str:
        scn = Path(self.scenario).stem if self.scenario.endswith((".yaml", ".yml")) else self.scenario
        return f"{scn}_{Path(self.controller).stem}_{self.mode}"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def scenario_controller_params(scenario) -> dict:
    """controller_node's parameters for a scenario run (SPEC 4.6): its axes; the reference from the
    plant's scenario player before the first sample (``await_trajectory``), so the run is the offline
    one bit for bit; reference steps allowed (the step tests); a restarted controller accepts the
    scenario re-sent with the run's start as its stamp (``trajectory.max_age_s``)."""
    sc = load_scenario(scenario)
    # a scenario is one script from the run's start: a controller that joins later takes the rest of it
    return {"axes": list(sc.axes), "await_trajectory": True, "trajectory.allow_steps": True,
            "trajectory.max_age_s": 1e9}


def make_nodes(spec: RunSpec) -> dict[str, NodeProcess]:
    """The three nodes of one run, configured for ``spec`` (not started)."""
    scenario = load_scenario(spec.scenario)
    logs = spec.out_dir / "logs" / spec.bag_name
    # no node runs on sim time: the plant is the clock; controller and recorder work from stamps
    plant = NodeProcess(
        "plant_node", "drillarm_plant", "plant_node",
        params={"use_sim_time": False, "scenario": spec.scenario, "clock_mode": spec.mode,
                "period_s": spec.period_s, "exit_at_end": True, "wait_for_subscribers": 2,
                "wait_for_truth_subscribers": 1,
                **spec.plant_params},
        log_path=logs / "plant_node.log")
    controller = NodeProcess(
        "controller_node", "drillarm_control", "controller_node",
        params={**scenario_controller_params(scenario), "controller": spec.controller,
                "clock_mode": spec.mode,
                "rate_hz": 1.0 / spec.period_s, "wait_for_subscribers": 1, **spec.controller_params},
        params_files=list(spec.params_files), log_path=logs / "controller_node.log")
    recorder = NodeProcess(
        "recorder_node", "drillarm_bringup", "recorder_node",
        params={"out_dir": str(spec.out_dir), "name": spec.bag_name,
                "axes": list(scenario.axes), "scenario": spec.scenario,
                "controller": spec.controller, "mode": spec.mode, **spec.recorder_params},
        log_path=logs / "recorder_node.log")
    return {"recorder": recorder, "controller": controller, "plant": plant}


def make_processes(spec: RunSpec) -> tuple[list[NodeProcess], dict[str, NodeProcess]]:
    """The processes of one run in start order (``spec.process_layout``) and, per node key,
    the process that runs it (not started). A group of several nodes is a ComposedProcess
    whose log is ``<node>+<node>....log`` beside the single nodes' logs."""
    nodes = make_nodes(spec)
    procs: list[NodeProcess] = []
    host: dict[str, NodeProcess] = {}
    for group in LAYOUTS[spec.process_layout]:
        members = [nodes[k] for k in group]
        if len(members) == 1:
            proc = members[0]
        else:
            names = [m.name for m in members]
            proc = ComposedProcess(
                f"composed process ({', '.join(names)})", "drillarm_bringup", "compose", members=members,
                compose_args=["--grace", repr(grace_period(spec)), *spec.compose_args],
                log_path=members[0].log_path.parent / ("+".join(names) + ".log"))
        procs.append(proc)
        host.update(dict.fromkeys(group, proc))
    return procs, host


def failed_nodes(proc: NodeProcess) -> list[str]:
    """The ``node <name> failed: ...`` lines (node_support.failed_node_line) of a process log."""
    if proc.log_path is None or not proc.log_path.exists():
        return []
    out = []
    for line in proc.log_path.read_text(errors="replace").splitlines():
        i = line.find("]: node ")
        if i >= 0 and " failed: " in line:
            out.append(line[i + 3:])
    return out


def _progress_bar(total_s: float, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm
    return tqdm(total=round(total_s, 3), unit="s sim", bar_format=(
        "{desc} {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}, {postfix}]"),
        file=sys.stderr, leave=False)


def _sim_time_from_log(plant: NodeProcess) -> float | None:
    """The plant logs ``t=<seconds>`` lines at a low rate; read the last one for progress."""
    if plant.log_path is None or not plant.log_path.exists():
        return None
    try:
        with open(plant.log_path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 4096))
            tail = fh.read().decode(errors="replace")
    except OSError:
        return None
    for line in reversed(tail.splitlines()):
        i = line.find("sim_time=")
        if i >= 0:
            try:
                return float(line[i + 9:].split()[0].rstrip("s,"))
            except ValueError:
                return None
    return None


def grace_period(spec: RunSpec) -> float:
    """How long plant and recorder run on after another node died, s: ``grace_s``, in lockstep
    plus the plant's ``lockstep_timeout_s`` (default 1 s), after which it centres the valves."""
    extra = float(spec.plant_params.get("lockstep_timeout_s", 1.0)) if spec.mode == "lockstep" else 0.0
    return spec.grace_s + extra


def run_graph(spec: RunSpec) -> Path:
    """Run one scenario through the real graph; returns the bag folder.

    Raises LaunchError (after stopping every node, bag finalised) when a node dies early.
    """
    scenario = load_scenario(spec.scenario)
    bag_dir = spec.out_dir / spec.bag_name
    if bag_dir.exists():
        raise LaunchError(f"{bag_dir} exists already; choose another --out (bags are never overwritten)")
    spec.out_dir.mkdir(parents=True, exist_ok=True)
    procs, host = make_processes(spec)
    env = _env()
    env.update(realtime.process_env(spec.mode, env))  # asynchronous publication in realtime (SPEC 9.1)
    started: list[NodeProcess] = []
    interrupted = False

    def on_signal(signum, _frame):  # Ctrl-C / SIGTERM: stop in order, keep the bag.
        nonlocal interrupted
        interrupted = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    bar = _progress_bar(scenario.duration_s, spec.progress)
    t0 = time.monotonic()
    failure: str | None = None
    try:
        for proc in procs:
            proc.start(env)
            started.append(proc)
        plant = host["plant"]
        last_t = 0.0
        while True:
            dead = wait_any_exit(started, timeout_s=0.25)
            now_sim = _sim_time_from_log(plant)
            if bar is not None and now_sim is not None and now_sim > last_t:
                bar.update(round(now_sim - last_t, 3))
                wall = time.monotonic() - t0
                bar.set_postfix_str(f"RTF {now_sim / wall:.2f}x" if wall > 0 else "")
                last_t = now_sim
            if interrupted:
                failure = "interrupted by signal; nodes stopped, bag finalised"
                break
            if dead is None:
                continue
            if dead is plant and dead.returncode == 0:
                break  # normal end of the scenario
            why = "".join(f"\n{line}" for line in failed_nodes(dead))
            failure = (f"{dead.name} exited with code {dead.returncode} before the scenario ended{why}"
                       f"\n--- last lines of its log ({dead.log_path}) ---\n{dead.tail()}")
            if dead is not plant and plant.alive():
                # Keep plant and recorder running so the bag shows how the arm responds; a lockstep
                # plant responds (valves centred, free run) only after its lockstep timeout.
                time.sleep(grace_period(spec))
            break
    finally:
        if bar is not None:
            bar.close()
        for key in ("controller", "plant", "recorder"):
            host[key].stop()  # a composed process: SIGINT once, it stops its nodes in order
        for s, h in old.items():
            signal.signal(s, h)
    rec = host["recorder"]
    if failure is None and rec.returncode not in (0, None):
        why = "".join(f"\n{line}" for line in failed_nodes(rec))
        failure = f"{rec.name} exited with code {rec.returncode}{why}\n{rec.tail()}"
    if failure is not None:
        raise LaunchError(failure)
    return bag_dir


def _scenario_arg(value: str) -> str:
    """A shipped scenario name or the path of a scenario YAML file (checked by loading it)."""
    try:
        load_scenario(value)
    except (ValueError, OSError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="launch", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", action="append", type=_scenario_arg, metavar="NAME|FILE.yaml",
                   help=f"scenario to run: {', '.join(list_scenarios())} or a scenario YAML file "
                        f"(repeatable; default {' and '.join(DEFAULT_SCENARIOS)})")
    p.add_argument("--controller", default="pltv_mpc",
                   help="named controller configuration (default pltv_mpc)")
    p.add_argument("--mode", choices=MODES, default="lockstep", help="clock mode (default lockstep)")
    p.add_argument("--layout", choices=tuple(LAYOUTS),
                   help="process layout: composed (all nodes in one process), composed_control (plant and "
                        "controller in one, recorder separate) or processes (one per node); default composed "
                        "in lockstep, processes in realtime")
    p.add_argument("--out", type=Path, help="output folder (default runs/<timestamp>/)")
    p.add_argument("--params-file", type=Path, action="append", default=[],
                   help="extra controller_node parameter YAML (e.g. a tuning result)")
    p.add_argument("--grace", type=float, default=2.0, help="s plant+recorder keep running after a node dies")
    p.add_argument("--no-analysis", action="store_true", help="record only")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    scenarios = args.scenario or list(DEFAULT_SCENARIOS)
    out = args.out or Path("runs") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    bags: list[Path] = []
    for name in scenarios:
        spec = RunSpec(scenario=name, controller=args.controller, mode=args.mode, out_dir=out,
                       grace_s=args.grace, params_files=args.params_file, layout=args.layout,
                       progress=not args.no_progress and sys.stderr.isatty())
        print(f"[launch] {name}: {args.controller}, {args.mode}, {spec.process_layout} -> "
              f"{out / spec.bag_name}", flush=True)
        t0 = time.monotonic()
        try:
            bags.append(run_graph(spec))
        except LaunchError as exc:
            print(f"[launch] ERROR: {exc}", file=sys.stderr, flush=True)
            return 1
        wall = time.monotonic() - t0
        dur = load_scenario(name).duration_s
        print(f"[launch] {name}: {dur:.1f} s simulated in {wall:.1f} s wall "
              f"(real-time factor {dur / wall:.2f}x)", flush=True)
    if args.no_analysis:
        return 0
    from .analysis import main as analyze_main
    return analyze_main([*map(str, bags), "--out", str(out)])


if __name__ == "__main__":
    sys.exit(main())
