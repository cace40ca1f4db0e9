"""Reproduce the paper's comparisons (its Tables 2-7) on this plant with one command.

``ros2 run drillarm_sim reproduce [--out DIR] [--offline] [--retune] [--layout L]``

Runs every case of the paper on both axes (paper_slew, paper_pitch) through the real
ROS 2 graph in lockstep (``--layout``: the launcher's process layout, default composed;
``--offline``: the offline simulator, bit-identical to lockstep by test), scores each bag
with the SPEC 6 metrics and writes ``report.md``: each table beside the paper's numbers,
the improvement ratios beside the paper's, plots like its Figures 10-15, and a verdict per
claim. The tuned parameters ship in the repository (configurations ``pltv_mpc``,
``pid_tuned``, ``adrc_tuned``), so no tuning is needed; ``--retune`` redoes the tuning
first (PSO, SPEC 4.3/4.4) and uses its result.

The paper's "ITAE" column equals 40 x MEAE in every row, i.e. it is the IAE of a 40 s run
(SPEC 6 Note): we report true ITAE and IAE, and compare the paper's column with our IAE.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCENARIO = {"slew": "paper_slew", "pitch": "paper_pitch"}
UNIT = {"slew": "rad", "pitch": "m"}
CASES = ("ltv_mpc", "pltv_mpc", "pltv_mpc_nofric", "pid", "adrc", "pid_tuned", "adrc_tuned")
LABEL = {"ltv_mpc": "LTV-MPC (untuned)", "pltv_mpc": "PLTV-MPC",
         "pltv_mpc_nofric": "PLTV-MPC, no friction comp.",
         "pid": "PID (paper gains)", "adrc": "ADRC (paper gains)", "pid_tuned": "PID (ITAE-tuned here)",
         "adrc_tuned": "ADRC (ITAE-tuned here)"}

# SPEC 7 / the paper's Tables 2-7: MEAE, SDAE, "ITAE" (= IAE of the 40 s run).
PAPER: dict[tuple[str, str], dict[str, float]] = {
    ("slew", "pid"): {"MEAE": 2.2367e-2, "SDAE": 4.1027e-2, "ITAE": 0.89468},
    ("slew", "adrc"): {"MEAE": 1.8724e-2, "SDAE": 4.5486e-2, "ITAE": 0.74898},
    ("slew", "ltv_mpc"): {"MEAE": 9.4452e-5, "SDAE": 1.5250e-4, "ITAE": 0.0037781},
    ("slew", "pltv_mpc_nofric"): {"MEAE": 3.7753e-4, "SDAE": 2.4909e-4, "ITAE": 0.015101},
    ("slew", "pltv_mpc"): {"MEAE": 5.049e-5, "SDAE": 1.5214e-4, "ITAE": 0.0020196},
    ("pitch", "pid"): {"MEAE": 8.2963e-3, "SDAE": 1.5718e-3, "ITAE": 0.33185},
    ("pitch", "adrc"): {"MEAE": 3.1975e-3, "SDAE": 5.0648e-3, "ITAE": 0.12790},
    ("pitch", "ltv_mpc"): {"MEAE": 5.4074e-5, "SDAE": 2.6499e-5, "ITAE": 0.0021629},
    ("pitch", "pltv_mpc_nofric"): {"MEAE": 3.4903e-4, "SDAE": 1.9807e-4, "ITAE": 0.0139610},
    ("pitch", "pltv_mpc"): {"MEAE": 1.0191e-5, "SDAE": 7.1937e-6, "ITAE": 0.0004077},
}

TABLES = (
    ("Table 2", "slew", "PSO tuning: LTV-MPC vs PLTV-MPC", ("ltv_mpc", "pltv_mpc")),
    ("Table 3", "pitch", "PSO tuning: LTV-MPC vs PLTV-MPC", ("ltv_mpc", "pltv_mpc")),
    ("Table 4", "slew", "without vs with friction compensation", ("pltv_mpc_nofric", "pltv_mpc")),
    ("Table 5", "pitch", "without vs with friction compensation", ("pltv_mpc_nofric", "pltv_mpc")),
    ("Table 6", "slew", "PID and ADRC vs PLTV-MPC", ("pid", "adrc", "pid_tuned", "adrc_tuned", "pltv_mpc")),
    ("Table 7", "pitch", "PID and ADRC vs PLTV-MPC", ("pid", "adrc", "pid_tuned", "adrc_tuned", "pltv_mpc")),
)
ACCURACY_GOAL = {"slew": 5e-5, "pitch": 2e-5}
"""Issue acceptance: tuned PLTV-MPC MEAE on the 40 s scenarios (paper: 5.05e-5 rad, 1.02e-5 m)."""


@dataclass
class Series:
    """One axis of one run, sampled at the control period (SI units)."""

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    metrics: dict
    status: str = "ok"


def _run_offline(axis: str, case: str) -> Series:
    from .simulate import simulate
    res = simulate(SCENARIO[axis], case)
    tr = res.axes[axis]
    return Series(tr.t, tr.r, tr.y, tr.u, dict(tr.metrics), tr.status)


def _run_graph(axis: str, case: str, bag_root: Path, layout: str | None = None) -> Series:
    from drillarm_bringup.analysis import axis_metrics, load_run
    from drillarm_bringup.launcher import RunSpec, run_graph
    bag = bag_root / f"{SCENARIO[axis]}_{case}_lockstep"
    if not bag.exists():  # re-use finished bags of an interrupted reproduce
        bag = run_graph(RunSpec(scenario=SCENARIO[axis], controller=case, out_dir=bag_root,
                                progress=sys.stderr.isatty(), layout=layout))
    run = load_run(bag)
    ax = run.axes[axis]
    met, _details = axis_metrics(ax, run.period_s)  # skips (and counts) samples missing in the bag
    return Series(ax.t, ax.r, ax.y, ax.u, met, graph_status(run, axis))


def graph_status(run, axis: str) -> str:
    """The offline simulator's loop status (simulate.axis_status: divergence monitor, divergence,
    stop contact, limit cycle in the holds) of one axis of a recorded run, on the samples that
    have reference and true position."""
    from drillarm_description.params import PlantParams

    from .simulate import axis_range, axis_status
    ax = run.axes[axis]
    ok = np.isfinite(ax.r) & np.isfinite(ax.y)
    lo, hi = axis_range(PlantParams(), axis)
    return axis_status(ax.t[ok], ax.r[ok], ax.y[ok], lo, hi, monitor_fired=run.monitor_fired.get(axis, False))


def ratio(new: float, old: float) -> float:
    """Improvement 1 - new/old (positive: new is better)."""
    return 1.0 - new / old if old > 0 else float("nan")


def _fmt(v: float) -> str:
    return f"{v:.4e}" if np.isfinite(v) else "n/a"


def _table(axis: str, cases: tuple[str, ...], runs: dict) -> str:
    u = UNIT[axis]
    lines = [f"| Control method | MEAE ({u}) | SDAE ({u}) | ITAE ({u} s^2) | IAE ({u} s) | max abs e ({u}) "
             f"| peak u (mA) | paper MEAE | paper SDAE | paper \"ITAE\" (=IAE) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        m = runs[(axis, c)].metrics
        p = PAPER.get((axis, c), {})
        st = runs[(axis, c)].status
        flag = f" ({st.replace('_', ' ')})" if st != "ok" else ""
        lines.append(f"| {LABEL[c]}{flag} | {_fmt(m['MEAE'])} | {_fmt(m['SDAE'])} | {_fmt(m['ITAE'])} | "
                     f"{_fmt(m['IAE'])} | {_fmt(m['max_abs_error'])} | {m['peak_current_A'] * 1e3:.2f} | "
                     f"{_fmt(p.get('MEAE', np.nan))} | {_fmt(p.get('SDAE', np.nan))} | "
                     f"{_fmt(p.get('ITAE', np.nan))} |")
    return "\n".join(lines)


def claims(runs: dict) -> list[dict]:
    """Each claim of the paper with our ratio, the paper's ratio and a verdict."""
    out = []
    for axis in ("slew", "pitch"):
        m = {c: runs[(axis, c)].metrics for c in CASES if (axis, c) in runs}
        for name, new, old in (("PSO tuning lowers MEAE (PLTV-MPC vs LTV-MPC)", "pltv_mpc", "ltv_mpc"),
                               ("friction compensation lowers MEAE", "pltv_mpc", "pltv_mpc_nofric")):
            ours = ratio(m[new]["MEAE"], m[old]["MEAE"])
            paper = ratio(PAPER[(axis, new)]["MEAE"], PAPER[(axis, old)]["MEAE"])
            out.append({"axis": axis, "claim": name, "ours": ours, "paper": paper,
                        "holds": bool(ours > 0),
                        "detail": f"MEAE {_fmt(m[old]['MEAE'])} -> {_fmt(m[new]['MEAE'])}"})
        for base in ("pid", "adrc", "pid_tuned", "adrc_tuned"):
            ours_meae = ratio(m["pltv_mpc"]["MEAE"], m[base]["MEAE"])
            ours_iae = ratio(m["pltv_mpc"]["IAE"], m[base]["IAE"])
            pb = base.replace("_tuned", "")
            paper = ratio(PAPER[(axis, "pltv_mpc")]["MEAE"], PAPER[(axis, pb)]["MEAE"])
            out.append({"axis": axis, "claim": f"PLTV-MPC beats {LABEL[base]} in MEAE and IAE",
                        "ours": ours_meae, "paper": paper, "holds": bool(ours_meae > 0 and ours_iae > 0),
                        "detail": f"MEAE {_fmt(m[base]['MEAE'])} vs {_fmt(m['pltv_mpc']['MEAE'])}; "
                                  f"IAE {_fmt(m[base]['IAE'])} vs {_fmt(m['pltv_mpc']['IAE'])}"})
        goal = ACCURACY_GOAL[axis]
        claim = f"PLTV-MPC reaches the paper's accuracy (MEAE <= {goal:g} {UNIT[axis]})"
        out.append({"axis": axis, "claim": claim,
                    "ours": m["pltv_mpc"]["MEAE"], "paper": PAPER[(axis, "pltv_mpc")]["MEAE"],
                    "holds": bool(m["pltv_mpc"]["MEAE"] <= goal), "detail": "absolute MEAE, not a ratio"})
    return out


def plot_tables(runs: dict, out: Path) -> list[Path]:
    """Figures like the paper's 10-15: positions and tracking errors of the compared cases."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    for fig_no, (table, axis, title, cases) in enumerate(TABLES, start=10):
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        ref = runs[(axis, cases[-1])]
        a1.plot(ref.t, ref.r, "k--", lw=1, label="reference")
        for c in cases:
            s = runs[(axis, c)]
            a1.plot(s.t, s.y, lw=1, label=LABEL[c])
            a2.plot(s.t, s.r - s.y, lw=1, label=LABEL[c])
        a1.set_ylabel(f"position ({UNIT[axis]})")
        a2.set_ylabel(f"error ({UNIT[axis]})")
        a2.set_xlabel("time (s)")
        a1.legend(fontsize=7)
        a1.set_title(f"Fig. {fig_no} analogue ({table}, {axis}): {title}")
        a2.set_yscale("symlog", linthresh=1e-5 if axis == "slew" else 1e-6)
        fig.tight_layout()
        p = out / f"fig{fig_no}_{axis}_{table.replace(' ', '').lower()}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(runs: dict, out: Path, mode: str) -> Path:
    figs = plot_tables(runs, out)
    cl = claims(runs)
    lines = ["# drillarm: the paper's Tables 2-7 on this plant", "",
             f"Generated {_dt.datetime.now():%Y-%m-%d %H:%M} by `reproduce` ({mode}). Scenarios "
             "paper_slew and paper_pitch (SPEC 5), 1 kHz control, nominal plant, ideal sensors "
             "(the paper's setting).", "",
             "The paper's \"ITAE\" equals 40 x MEAE in every row: it is the IAE of a 40 s run. Our ITAE "
             "is the true time-weighted integral; compare the paper's column with our IAE.", ""]
    for (table, axis, title, cases), fig in zip(TABLES, figs, strict=True):
        lines += [f"## {table} ({axis}): {title}", "", _table(axis, cases, runs), "",
                  f"![{table}]({fig.name})", ""]
    lines += ["## Claims", "", "| axis | claim | ours | paper | verdict | detail |",
              "|---|---|---|---|---|---|"]
    for c in cl:
        is_ratio = "accuracy" not in c["claim"]
        ours = f"{c['ours'] * 100:.1f} %" if is_ratio else _fmt(c["ours"])
        paper = f"{c['paper'] * 100:.1f} %" if is_ratio else _fmt(c["paper"])
        lines.append(f"| {c['axis']} | {c['claim']} | {ours} | {paper} | "
                     f"{'holds' if c['holds'] else '**does not hold**'} | {c['detail']} |")
    lines += ["", "Ratios are improvements 1 - new/old in MEAE. The plant here is not the paper's (SPEC 1: "
              "several parameters were chosen), so absolute numbers differ; orderings and ratios are what is "
              "compared."]
    p = out / "report.md"
    p.write_text("\n".join(lines) + "\n")
    (out / "reproduce.json").write_text(json.dumps(
        {"mode": mode, "runs": {f"{a}/{c}": s.metrics | {"status": s.status} for (a, c), s in runs.items()},
         "claims": cl}, indent=2, default=float))
    return p


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="reproduce", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="output folder (default runs/reproduce-<timestamp>/)")
    ap.add_argument("--offline", action="store_true", help="offline simulator instead of the ROS graph")
    ap.add_argument("--retune", action="store_true", help="redo PSO/ITAE tuning first (long)")
    from drillarm_bringup.launcher import LAYOUTS, default_layout
    ap.add_argument("--layout", choices=tuple(LAYOUTS),
                    help="process layout of the graph runs (launcher --layout; default composed)")
    ap.add_argument("--axis", choices=("slew", "pitch"), action="append", help="only this axis (repeatable)")
    args = ap.parse_args(argv)
    out = args.out or Path("runs") / f"reproduce-{_dt.datetime.now():%Y%m%d-%H%M%S}"
    out.mkdir(parents=True, exist_ok=True)
    if args.retune:
        from .tune import retune_all
        retune_all(out / "tuning")
    axes = args.axis or ["slew", "pitch"]
    runs: dict[tuple[str, str], Series] = {}
    for axis in axes:
        for case in CASES:
            print(f"[reproduce] {axis}: {case}", flush=True)
            runs[(axis, case)] = (_run_offline(axis, case) if args.offline
                                  else _run_graph(axis, case, out / "bags", args.layout))
    if set(axes) != {"slew", "pitch"}:
        print("[reproduce] report needs both axes; metrics only:", flush=True)
        for (a, c), s in runs.items():
            print(f"  {a:5s} {c:16s} MEAE {s.metrics['MEAE']:.4e}")
        return 0
    rep = write_report(runs, out, "offline simulator" if args.offline else
                       f"ROS 2 graph, lockstep, {args.layout or default_layout('lockstep')} layout")
    print(rep.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
