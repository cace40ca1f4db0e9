"""PSO tuning CLI (SPEC 4.3, 4.4): ``ros2 run drillarm_sim tune`` / ``python -m drillarm_sim.tune``.

Examples::

    tune --controller mpc --axis slew --swarm 100 --iterations 100 --seed 0      # paper budget
    tune --controller mpc --axis slew pitch --swarm 20 --iterations 10 --workers 2
    tune --controller pid --axis slew pitch --ship        # re-tune PID by ITAE, write config/pid_tuned.yaml
    tune ... --resume                                     # continue from the checkpoints in --out
    tune ... --scheduler tcp://10.0.0.5:8786              # evaluate on a Dask cluster

Per axis the tuner minimises the objective of objective.py summed over the axis's tuning
cases (default: the SPEC 4.3 step test step_<axis>, the small-signal precision case
tune_<axis> and that case on the field plant tune_<axis>_field, each normalised on its own;
``--scenario`` replaces them, repeatable), then
validates the best set on the 40 s scenario (paper_slew / paper_pitch) next to the base
configuration (and, for the MPC, the paper's optimum) and prints the metric rows.

Outputs in ``--out`` (default ``tune_runs/<name>``):
``<name>.yaml`` parameter file (layout of config/*.yaml with ``inherits: <base>`` and only the
tuned values, so it never goes stale when the base changes; ``simulate --controller <name>.yaml``
and, for a shipped name, ``controller_node --ros-args --params-file <name>.yaml`` load it as is),
``<name>.json`` (AHP, normalisers, full PSO history and every evaluated particle, validation),
``<name>_<axis>_convergence.png``, ``<name>_<axis>_checkpoint.json`` (rewritten after every
iteration; ``--resume`` continues from it to the same final result).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from drillarm_control.configs import CONFIG_DIR, INHERITS, ControllerConfig, load_config

from .ahp import OBJECTIVE_MATRIX, objective_weights
from .objective import (
    TUNED_SECTION,
    TUNING_CASES,
    VALIDATION_SCENARIO,
    config_to_data,
    make_objective,
    space_for,
    with_params,
    write_config_yaml,
)
from .pso import PSOOptions, atomic_write_text, make_backend, run_pso, save_convergence_plot

#: --controller choice -> (base configuration, name of the tuned configuration).
#: PLTV-MPC = the PSO-tuned LTV-MPC (paper): the base is the untuned ltv_mpc configuration, and
#: ``--ship`` writes config/pltv_mpc.yaml (inherits: ltv_mpc); pid_tuned / adrc_tuned inherit pid / adrc.
CONTROLLERS: dict[str, tuple[str, str]] = {"mpc": ("ltv_mpc", "pltv_mpc"), "pid": ("pid", "pid_tuned"),
                                           "adrc": ("adrc", "adrc_tuned")}

#: The paper's optimum (SPEC 4.2), put into the initial swarm of every MPC tuning next to the base.
PAPER_OPTIMUM: dict[str, Any] = {"Np": 10, "Nc": 3, "Q": 2e12, "R": 8e4, "S": 1100.0}

#: SPEC 6 metrics of a validation row (tune records, docs/tuning/validation.*).
VALIDATION_KEYS = ("MEAE", "SDAE", "ITAE", "IAE", "max_abs_error", "final_abs_error", "rms_current_A",
                   "peak_current_A")


def parse_ranges(items: list[str] | None) -> dict[str, tuple[float, float]]:
    """``["Q=2e10:2e17", ...]`` -> {"Q": (2e10, 2e17)}; ValueError on a malformed item."""
    out: dict[str, tuple[float, float]] = {}
    for item in items or []:
        try:
            name, rest = item.split("=", 1)
            lo, hi = rest.split(":", 1)
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--range {item!r}: expected NAME=LO:HI, e.g. Q=2e10:2e17") from None
    return out


_UNITS_NOTE = {"eso_mpc": "MPC weights act on y in rad or m and u in mA (SPEC 4.2); other values SI.",
               "pid": "Gains: output in gain_unit A (1e-3: mA) per rad or m (SPEC 4.4); other values SI.",
               "adrc": "Gains: output in gain_unit A (1e-3: mA), b0 per gain_unit (SPEC 4.4); rest SI."}


def _fmt_space(space) -> str:
    return ", ".join(f"{p.name} {p.lo:g}..{p.hi:g}" + (f" (<= {p.upper})" if p.upper else "")
                     + ("" if p.kind == "float" else f" {p.kind}") for p in space.params)


def _fmt_params(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())


def current_values(config: ControllerConfig, axis: str, names: tuple[str, ...]) -> dict[str, Any]:
    """The base configuration's own values of the tuned parameters (to seed particle 0)."""
    ac = config.axis(axis)
    sec = ac.get(TUNED_SECTION[config.kind])
    out = {}
    for n in names:
        out[n] = ac.get("eso").w0 if n == "w0" else getattr(sec, n)
    return out


def validate(axis: str, config: ControllerConfig, scenario: str | None = None) -> dict[str, Any]:
    """SPEC 6 metrics of ``config`` on the axis's 40 s scenario (offline simulator)."""
    from .simulate import simulate

    res = simulate(scenario or VALIDATION_SCENARIO[axis], config, axes=(axis,))
    tr = res.axes[axis]
    out = {k: tr.metrics[k] for k in VALIDATION_KEYS}
    out.update({"status": tr.status, "fallbacks": tr.fallbacks, "scenario": res.scenario})
    return out


def format_validation(axis: str, rows: dict[str, dict[str, Any]]) -> str:
    unit = "rad" if axis == "slew" else "m"
    lines = [f"validation on {VALIDATION_SCENARIO[axis]} ({axis}, errors in {unit}; ITAE = int t|e| dt, "
             "IAE = int |e| dt; currents in mA)",
             "| config | status | MEAE | SDAE | ITAE | IAE | max err | final err | RMS u mA | peak u mA |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, m in rows.items():
        lines.append(f"| {name} | {m['status']} | {m['MEAE']:.4e} | {m['SDAE']:.4e} | {m['ITAE']:.4e} | "
                     f"{m['IAE']:.4e} | {m['max_abs_error']:.4e} | {m['final_abs_error']:.3e} | "
                     f"{m['rms_current_A'] * 1e3:.3f} | {m['peak_current_A'] * 1e3:.3f} |")
    return "\n".join(lines)


def tune_axis(axis: str, base: ControllerConfig, *, name: str, out_dir: Path, options: PSOOptions, seed: int,
              backend, norm_config: str | ControllerConfig | None = None, tune_w0: bool = False,
              ranges: dict[str, tuple[float, float]] | None = None, resume: bool = False,
              max_iterations: int | None = None, progress: bool = True, early_stop: bool = True,
              seed_base: bool = True, scenarios=None,
              log=print) -> tuple[ControllerConfig, dict[str, Any]]:
    """Tune one axis of ``base``; returns (tuned configuration, JSON-able record).

    scenarios: tuning cases (names or YAML paths); default TUNING_CASES[axis] (the step test, the
    precision case and the field case).
    """
    objective, info = make_objective(axis, base, norm_config=norm_config, scenarios=scenarios)
    space = space_for(base.kind, tune_w0=tune_w0, overrides=ranges)
    for ci in info["cases"]:
        log(f"[{axis}] objective {info['objective']} on {ci['scenario']}, normalised by "
            f"{info['norm_config']}: "
            + ", ".join(f"{k}={v:.6g}" for k, v in ci["norm_terms"].items()))
    initial = []
    if seed_base:
        # particle 0: the base as it is; particle 1 (MPC): the paper's optimum. The result is
        # then never worse than either on this objective.
        candidates = [("base", lambda: current_values(base, axis, space.names))]
        if base.kind == "eso_mpc":
            candidates.append(("paper optimum", lambda: {**current_values(base, axis, space.names),
                                                         **PAPER_OPTIMUM}))
        for label, make in candidates:
            try:
                vals = make()
                space.encode(vals)
            except ValueError as exc:
                log(f"[{axis}] {label} values not put into the initial swarm: {exc}")
                continue
            if vals not in initial and len(initial) < options.swarm_size:
                initial.append(vals)
    t0 = time.perf_counter()
    res = run_pso(objective, space, options, seed=seed, backend=backend,
                  checkpoint=out_dir / f"{name}_{axis}_checkpoint.json", resume=resume,
                  initial_points=initial,
                  max_iterations=max_iterations, progress=progress, desc=f"{name}:{axis}",
                  problem=objective.describe(), early_stop=early_stop)
    wall = time.perf_counter() - t0
    save_convergence_plot(res, out_dir / f"{name}_{axis}_convergence.png", title=f"{name}, {axis} axis")
    tuned = with_params(base, axis, res.best_params, name=name)
    record = {"axis": axis, "info": info, "wall_s_this_call": wall, "pso": res.to_json_dict()}
    best_eval = objective.evaluate(res.best_params)
    record["best_terms"] = {c["scenario"]: {"cost": c["cost"], **{k: v for k, v in c.get("terms", {}).items()
                                                                  if k != "metrics"}}
                            for c in best_eval["cases"]}
    record["tuned_keys"] = list(space.names)
    log(f"[{axis}] best J = {res.best_cost:.6g} after {res.iterations_done}/{options.iterations} iterations "
        f"({'complete' if res.complete else 'partial'}): " + _fmt_params(res.best_params))
    return tuned, record


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tune",
                                 description="PSO tuning of the drill-arm controllers (SPEC 4.3, 4.4).",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--controller", choices=sorted(CONTROLLERS), default="mpc",
                    help="mpc: (Np, Nc, Q, R, S[, w0]) on the improved AHP objective; "
                         "pid / adrc: gains by ITAE")
    ap.add_argument("--axis", nargs="+", choices=("slew", "pitch"), default=["slew", "pitch"])
    ap.add_argument("--base", default=None, help="configuration the values go into (name or YAML path); "
                    "default: ltv_mpc / pid / adrc")
    ap.add_argument("--name", default=None,
                    help="name of the tuned configuration; default: pltv_mpc / pid_tuned / adrc_tuned")
    ap.add_argument("--norm-config", default=None,
                    help="configuration whose terms on each case normalise J (default: ltv_mpc for mpc, "
                         "the base as given for pid/adrc)")
    ap.add_argument("--swarm", type=int, default=100, help="particles (paper: 100)")
    ap.add_argument("--iterations", type=int, default=100,
                    help="swarm evaluations incl. the initial one (paper: 100)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    ap.add_argument("--scheduler", default=None,
                    help="Dask scheduler address (tcp://host:8786); overrides --workers")
    ap.add_argument("--out", default=None, help="output folder (default: tune_runs/<name>)")
    ap.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    ap.add_argument("--max-iterations", type=int, default=None,
                    help="stop after this many iterations in this call (resume later)")
    ap.add_argument("--scenario", action="append", default=None, metavar="NAME_OR_PATH",
                    help="tuning case (scenario name or YAML path), repeatable; replaces the default cases "
                         + "; ".join(f"{a}: {' + '.join(c)}" for a, c in TUNING_CASES.items())
                         + "; each must contain every --axis")
    ap.add_argument("--tune-w0", action="store_true",
                    help="also tune the ESO bandwidth w0 (mpc only), 10..300 rad/s, log scale")
    ap.add_argument("--range", action="append", metavar="NAME=LO:HI",
                    help="override a search range (repeatable)")
    ap.add_argument("--no-seed-base", action="store_true",
                    help="do not put the base values (and, for mpc, the paper's optimum) into the "
                         "initial swarm")
    ap.add_argument("--no-early-stop", action="store_true",
                    help="simulate every particle to the end (same result, slower)")
    ap.add_argument("--no-validate", action="store_true", help="skip the 40 s validation runs")
    ap.add_argument("--no-progress", action="store_true", help="no tqdm progress bar")
    ap.add_argument("--ship", action="store_true",
                    help=f"also write the YAML into the package's config folder ({CONFIG_DIR})")
    # PSO coefficients (defaults: PSOOptions)
    d = PSOOptions()
    ap.add_argument("--w-start", type=float, default=d.w_start, help="inertia weight at the first update")
    ap.add_argument("--w-end", type=float, default=d.w_end, help="inertia weight at the last update")
    ap.add_argument("--c1", type=float, default=d.c1, help="cognitive coefficient")
    ap.add_argument("--c2", type=float, default=d.c2, help="social coefficient")
    ap.add_argument("--v-max", type=float, default=d.v_max, help="velocity clamp, fraction of each range")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _run(args, argv)
    except ValueError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        return 2


def _run(args, argv) -> int:
    base_name, default_name = CONTROLLERS[args.controller]
    # inherits: a shipped name as is, a file by its absolute path
    base_ref = (str(Path(args.base).resolve()) if args.base and Path(args.base).suffix
                else (args.base or base_name))
    base = load_config(base_ref)
    expected = {"mpc": "eso_mpc", "pid": "pid", "adrc": "adrc"}[args.controller]
    if base.kind != expected:
        raise ValueError(f"--base {base.name!r} is of kind {base.kind!r}, --controller {args.controller} "
                         f"needs {expected!r}")
    name = args.name or default_name
    if name == base.name:
        raise ValueError(f"--name {name!r} is the base's own name: the tuned file would inherit from itself")
    out_dir = Path(args.out or Path("tune_runs") / name)
    out_dir.mkdir(parents=True, exist_ok=True)
    options = PSOOptions(swarm_size=args.swarm, iterations=args.iterations, w_start=args.w_start,
                         w_end=args.w_end, c1=args.c1, c2=args.c2, v_max=args.v_max)
    ranges = parse_ranges(args.range)
    if args.controller == "mpc":
        ahp = objective_weights()
        print("AHP pairwise matrix (tracking, actuator, steady state; Saaty scale):")
        for row in OBJECTIVE_MATRIX:
            print("   " + "  ".join(f"{v:6.3f}" for v in row))
        print(ahp.describe())
    cmd = "tune " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    record: dict[str, Any] = {"name": name, "command": cmd, "controller": args.controller, "base": base.name,
                              "seed": args.seed, "options": asdict(options), "axes": {}}
    tuned = base
    # pid / adrc: J = ITAE / ITAE(base as given), also for the second axis (whose base is then
    # the configuration with the first axis already tuned)
    norm_config = args.norm_config or (None if base.kind == "eso_mpc" else base)
    backend = make_backend(args.workers, args.scheduler)
    print(f"backend: {backend.name}, workers {backend.workers}; swarm {options.swarm_size} x "
          f"{options.iterations} iterations, seed {args.seed}")
    try:
        for axis in args.axis:
            tuned_axis, rec = tune_axis(
                axis, tuned, name=name, out_dir=out_dir, options=options, seed=args.seed, backend=backend,
                norm_config=norm_config, tune_w0=args.tune_w0, ranges=ranges, resume=args.resume,
                max_iterations=args.max_iterations, progress=not args.no_progress,
                early_stop=not args.no_early_stop, seed_base=not args.no_seed_base, scenarios=args.scenario)
            tuned = tuned_axis
            record["axes"][axis] = rec
    finally:
        backend.close()

    complete = all(r["pso"]["complete"] for r in record["axes"].values())
    desc = (f"PSO-tuned {base.kind} ({', '.join(args.axis)}), seed {args.seed}, swarm {options.swarm_size} x "
            f"{options.iterations}" + ("" if complete else " (PARTIAL)"))
    tuned = replace(tuned, name=name, description=desc)
    header = "\n".join([
        f"{name}: {desc}.",
        f"Generated by: {cmd}",
        *(f"{a}: best J = {r['pso']['best_cost']:.6g} ({r['info']['objective']} objective on "
          f"{r['info']['scenario']}, normalised by {r['info']['norm_config']}); values "
          + _fmt_params(r["pso"]["best_params"])
          for a, r in record["axes"].items()),
        "Search space: " + _fmt_space(space_for(base.kind, tune_w0=args.tune_w0, overrides=ranges)),
        _UNITS_NOTE[base.kind] + " ROS 2 parameter-file layout.",
    ])
    header += f"\n{INHERITS}: {base_ref}; only the tuned values are written, the rest comes from the base."
    keys = {a: r["tuned_keys"] for a, r in record["axes"].items()}
    tuned = replace(tuned, inherits=base_ref)
    yaml_path = write_config_yaml(tuned, out_dir / f"{name}.yaml", header=header, inherits=base_ref,
                                  only=keys)
    print(f"wrote {yaml_path}")
    if args.ship:
        shipped = write_config_yaml(tuned, CONFIG_DIR / f"{name}.yaml", header=header, inherits=base_ref,
                                    only=keys)
        print(f"wrote {shipped}")
    record["config"] = config_to_data(tuned)
    record["config_file"] = config_to_data(tuned, inherits=base_ref, only=keys)

    if not args.no_validate:
        for axis in args.axis:
            rows = {base.name: validate(axis, base)}
            if base.kind == "eso_mpc":
                rows["paper optimum"] = validate(axis, with_params(base, axis, PAPER_OPTIMUM, name="paper"))
            rows[name] = validate(axis, tuned)
            record["axes"][axis]["validation"] = rows
            print(format_validation(axis, rows))
    atomic_write_text(out_dir / f"{name}.json", json.dumps(record, indent=1))
    print(f"wrote {out_dir / (name + '.json')}")
    return 0


def retune_all(out_dir: str | Path, *, swarm: int = 100, iterations: int = 100, seed: int = 0,
               workers: int | None = None, scheduler: str | None = None, ship: bool = True,
               resume: bool = True) -> dict[str, Path]:
    """Redo every tuning of the project (SPEC 4.3 MPC on both axes, SPEC 4.4 PID and ADRC by ITAE).

    Writes each result under ``out_dir/<name>/`` and, with ``ship=True``, into the package's
    config folder (pltv_mpc, pid_tuned, adrc_tuned), where the named configurations are
    loaded from. Resumable (``resume=True`` continues interrupted runs). Returns name -> YAML path.
    """
    out_dir = Path(out_dir)
    paths: dict[str, Path] = {}
    for controller in ("pid", "adrc", "mpc"):
        name = CONTROLLERS[controller][1]
        argv = ["--controller", controller, "--axis", "slew", "pitch", "--swarm", str(swarm), "--iterations",
                str(iterations), "--seed", str(seed), "--out", str(out_dir / name)]
        argv += ["--scheduler", scheduler] if scheduler else (["--workers", str(workers)] if workers else [])
        argv += (["--resume"] if resume else []) + (["--ship"] if ship else [])
        if main(argv) != 0:
            raise RuntimeError(f"tuning {name} failed (tune {' '.join(argv)})")
        paths[name] = (CONFIG_DIR if ship else out_dir / name) / f"{name}.yaml"
    return paths


if __name__ == "__main__":
    sys.exit(main())
