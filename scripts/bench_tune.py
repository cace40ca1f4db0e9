#!/usr/bin/env python3
"""Benchmark of PSO tuning (SPEC 4.3): closed-loop evaluations per second and the wall time
of a paper-size run (swarm 100 x 100 iterations) for one axis.

It runs the real tuner (objective.py on the axis's tuning cases, by default the step test, the
precision case and the field case, one evaluation = the three cases; ProcessBackend with --workers) for a few
iterations of a full-size swarm and *extrapolates* the 100-iteration wall time from them:
t(100) ~= t_1 + 99 * mean(t_2 .. t_k). Iteration 1 evaluates every particle to the end; from
iteration 2 on the early stop (personal-best bound) cuts runs short. Early iterations have the
weakest bounds, so the extrapolation is an upper estimate.

``--checkpoint FILE`` instead reports the MEASURED wall time of a finished (or partial) tuning
run from its checkpoint (tune writes <name>_<axis>_checkpoint.json with every iteration's wall).

``--replay RUN.json --at 1,10,50,90`` re-evaluates whole iterations of a finished run (the
tuning record tune writes, with every evaluated particle): the swarm as it was at those
iterations, each particle bounded by its personal best from the record, on ``--workers``
processes, timed; the 100-iteration wall is interpolated from them (measured iterations,
linear in between). It also checks the record: every complete evaluation must give the
recorded cost to the bit, every stopped one a bound above the personal best. ``--order
listed`` runs the cases in their listed order instead of the field case first.

    python scripts/bench_tune.py --axis slew --workers 2 --iterations 3 [--swarm 100] [--json out.json]
    python scripts/bench_tune.py --checkpoint tune_runs/pltv_mpc/pltv_mpc_slew_checkpoint.json
    python scripts/bench_tune.py --replay tune_runs/pltv_mpc/pltv_mpc.json --axis slew --at 1,10,30,60,90

Goal (brief): a paper-size run of one axis within 30 minutes on this machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--axis", choices=("slew", "pitch"), default="slew")
    ap.add_argument("--controller", default="ltv_mpc", help="base configuration (eso_mpc kind)")
    ap.add_argument("--scenario", action="append", default=None,
                    help="tuning case (repeatable); default: the axis's TUNING_CASES")
    ap.add_argument("--checkpoint", default=None,
                    help="report the measured wall time of the run in this PSO checkpoint instead")
    ap.add_argument("--norm-config", default=None, help="default: ltv_mpc if shipped, else the base")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--swarm", type=int, default=100)
    ap.add_argument("--iterations", type=int, default=3, help="measured iterations (>= 2)")
    ap.add_argument("--target-iterations", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="write the figures to this file")
    ap.add_argument("--replay", default=None, metavar="RUN.json",
                    help="re-evaluate iterations of the run in this tuning record (see --at)")
    ap.add_argument("--at", default="1,10,30,60,90", help="--replay: iterations (1-based), comma-separated")
    ap.add_argument("--order", choices=("default", "listed"), default="default",
                    help="--replay: case order (default: the field case first)")
    args = ap.parse_args(argv)
    if args.checkpoint:
        return _from_checkpoint(args.checkpoint, args.json)
    if args.replay:
        warnings.filterwarnings("ignore", category=PendingDeprecationWarning)
        at = sorted({int(x) for x in args.at.split(",") if x.strip()})
        return _replay(args.replay, args.axis, at, args.workers, args.order, args.json)
    if args.iterations < 2:
        ap.error("--iterations must be >= 2 (iteration 1 has no early stop)")
    warnings.filterwarnings("ignore", category=PendingDeprecationWarning)

    from drillarm_control.configs import list_configs
    from drillarm_sim.objective import make_objective, mpc_space
    from drillarm_sim.pso import ProcessBackend, PSOOptions, run_pso

    norm = args.norm_config or ("ltv_mpc" if "ltv_mpc" in list_configs() else args.controller)
    obj, info = make_objective(args.axis, args.controller, norm_config=norm, scenarios=args.scenario)
    space = mpc_space()

    # single-evaluation time in this process (no pool), full run
    t0 = time.perf_counter()
    obj({"Np": 10, "Nc": 3, "Q": 2e12, "R": 8e4, "S": 1100.0})
    t_single = time.perf_counter() - t0

    opts = PSOOptions(swarm_size=args.swarm, iterations=args.target_iterations)
    t0 = time.perf_counter()
    with ProcessBackend(workers=args.workers) as backend:
        t_pool = time.perf_counter() - t0
        res = run_pso(obj, space, opts, seed=args.seed, backend=backend, max_iterations=args.iterations,
                      progress=True, desc=f"bench {args.axis}", problem=obj.describe())
    walls = [h["wall_s"] for h in res.history]
    n = args.swarm
    full_rate = n / walls[0]
    later = walls[1:]
    later_rate = n * len(later) / sum(later)
    extrapolated = walls[0] + (args.target_iterations - 1) * (sum(later) / len(later))
    out = {
        "axis": args.axis, "scenario": info["scenario"], "workers": args.workers, "swarm": n,
        "cores": os.cpu_count(), "single_eval_s": t_single, "pool_start_s": t_pool,
        "iteration_wall_s": walls, "evals_per_s_full": full_rate, "evals_per_s_early_stop": later_rate,
        "target": f"{n} x {args.target_iterations}",
        "extrapolated_wall_s": extrapolated, "measured_iterations": args.iterations,
        "best_cost_after_measured": res.best_cost, "cases_per_evaluation": len(obj.cases),
        "load_average": os.getloadavg(),
    }
    print(f"axis {args.axis} ({info['scenario']}: {len(obj.cases)} x 3 s simulated per evaluation), "
          f"{args.workers} workers on {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    print(f"single evaluation in-process: {t_single:.3f} s; pool start {t_pool:.2f} s")
    print(f"iteration 1 (full runs):       {walls[0]:.1f} s -> {full_rate:.2f} evaluations/s")
    print(f"iterations 2..{args.iterations} (early stop): {sum(later) / len(later):.1f} s each -> "
          f"{later_rate:.2f} evaluations/s")
    print(f"{n} x {args.target_iterations} run, EXTRAPOLATED from {args.iterations} measured iterations: "
          f"{extrapolated:.0f} s = {extrapolated / 60:.1f} min (goal: 30 min)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


def _replay(path: str, axis: str, at: list[int], workers: int, order: str, json_out: str | None) -> int:
    import numpy as np
    from drillarm_sim.objective import CaseSumObjective, make_objective
    from drillarm_sim.pso import ProcessBackend

    with open(path) as fh:
        rec = json.load(fh)
    ax = rec["axes"][axis]
    pso, info = ax["pso"], ax["info"]
    ev = pso.get("evaluations") or {}
    if not ev.get("params"):
        print(f"{path} has no evaluated particles (docs/tuning keeps them out; use the run folder's record)",
              file=sys.stderr)
        return 2
    names, params, costs = ev["names"], ev["params"], np.asarray(ev["costs"], dtype=float)
    n = int(pso["options"]["swarm_size"])
    total_iters = int(pso["iterations_done"])
    if not at or at[0] < 1 or at[-1] > total_iters:
        print(f"--at must lie in 1..{total_iters}", file=sys.stderr)
        return 2
    obj, _ = make_objective(axis, rec["base"], norm_config=info["norm_config"], scenarios=info["scenarios"])
    if order == "listed":
        obj = CaseSumObjective(obj.cases, order=tuple(range(len(obj.cases))))
    walls, mismatches, stopped = {}, 0, {}
    with ProcessBackend(workers=workers) as backend:
        for k in at:
            idx = range((k - 1) * n, k * n)
            batch = [{nm: (int(v) if nm in ("Np", "Nc") else v)
                      for nm, v in zip(names, params[i], strict=True)} for i in idx]
            bounds = None if k == 1 else [float(costs[j:(k - 1) * n:n].min()) for j in range(n)]
            t0 = time.perf_counter()
            got = np.asarray(backend.map(obj, batch, bounds), dtype=float)
            walls[k] = time.perf_counter() - t0
            want = costs[list(idx)]
            bnd = np.full(n, np.inf) if bounds is None else np.asarray(bounds)
            # exact where the record is complete; a stopped run on either side is above the bound
            ok = (got == want) | ((got > bnd) & (want > bnd))
            mismatches += int(np.count_nonzero(~ok))
            stopped[k] = int(np.count_nonzero(got != want))
            print(f"iteration {k}: {walls[k]:.1f} s for {n} particles ({stopped[k]} costs differ from the "
                  "record: stopped at the bound at another point)", flush=True)
    if at[0] != 1:
        print(f"note: iteration 1 (no early stop) not re-run; iterations 1..{at[0]} counted at iteration "
              f"{at[0]}'s wall", flush=True)
    ks = np.arange(1, total_iters + 1)
    interp = np.interp(ks, np.array(at, dtype=float), np.array([walls[k] for k in at]))
    est = float(interp.sum())
    out = {"record": path, "axis": axis, "order": list(obj.order), "scenarios": info["scenarios"],
           "workers": workers, "cores": os.cpu_count(), "swarm": n, "iterations": total_iters,
           "measured_iteration_wall_s": walls, "differ_from_record": stopped,
           "interpolated_wall_s": est, "record_mismatches": mismatches, "load_average": os.getloadavg()}
    print(f"{axis}: case order {[info['scenarios'][i] for i in obj.order]}, {workers} workers, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{n} x {total_iters} run, INTERPOLATED from {len(at)} re-run iterations {at}: {est:.0f} s = "
          f"{est / 60:.1f} min (goal: 30 min); record check: {mismatches} mismatches")
    if json_out:
        with open(json_out, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0 if mismatches == 0 else 1


def _from_checkpoint(path: str, json_out: str | None) -> int:
    with open(path) as fh:
        ck = json.load(fh)
    hist = ck["history"]
    n = ck["fingerprint"]["options"]["swarm_size"]
    target = ck["fingerprint"]["options"]["iterations"]
    walls = [h["wall_s"] for h in hist]
    total = sum(walls)
    out = {"checkpoint": path, "swarm": n, "iterations_done": len(hist), "target_iterations": target,
           "measured_wall_s": total, "evals_per_s_mean": n * len(hist) / total if total else float("nan"),
           "iteration_wall_s_min_median_max": [min(walls), sorted(walls)[len(walls) // 2], max(walls)],
           "best_cost": hist[-1]["best_cost"], "best_params": hist[-1]["best_params"]}
    print(f"{path}: {n} x {len(hist)}/{target} iterations, MEASURED wall {total:.0f} s = "
          f"{total / 60:.1f} min, {out['evals_per_s_mean']:.2f} evaluations/s on average; "
          "iteration wall min/median/max "
          + "/".join(f"{w:.1f}" for w in out["iteration_wall_s_min_median_max"]) + " s")
    if json_out:
        with open(json_out, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
