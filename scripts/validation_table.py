#!/usr/bin/env python3
"""SPEC 6 metrics of every shipped configuration on the 40 s paper scenarios (offline simulator).

    source scripts/bootstrap.sh && python scripts/validation_table.py [--out docs/tuning] [--solver osqp]

Writes ``validation.md`` (one table per scenario) and ``validation.json``
(``"<scenario>/<config>"`` -> status and metrics, SI units) into ``--out``; prints the markdown.
The runs are deterministic, so the files change only when a controller, the plant or a
scenario does. ``--solver`` runs the eso_mpc configurations with that QP backend instead of the
configured one (``mpc.solver``; the baselines have no QP and are unchanged); ``--only`` limits
the configurations.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from drillarm_control.configs import load_config
from drillarm_sim.tune import VALIDATION_KEYS, validate

CONFIGS = ("pltv_mpc", "pltv_mpc_paper", "ltv_mpc", "pltv_mpc_nofric", "pid", "pid_tuned", "adrc",
           "adrc_tuned")
SCENARIOS = (("paper_slew", "slew", "rad"), ("paper_pitch", "pitch", "m"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None,
                    help="folder for validation.md / validation.json (validation_<solver>.* with --solver; "
                         "default: print only)")
    ap.add_argument("--solver", default=None, help="QP backend of the eso_mpc configurations (daqp, osqp)")
    ap.add_argument("--only", nargs="+", default=None, help="only these configurations")
    args = ap.parse_args(argv)
    rows: dict[str, dict] = {}
    lines: list[str] = []
    for scenario, axis, unit in SCENARIOS:
        lines += [f"### {scenario} ({axis}; errors in {unit}; ITAE = int t|e| dt in {unit} s^2, "
                  f"IAE = int |e| dt in {unit} s)", "",
                  "| config | status | MEAE | SDAE | ITAE | IAE | max abs e | RMS u mA | peak u mA |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for cfg in args.only or CONFIGS:
            config = load_config(cfg)
            if args.solver and config.kind == "eso_mpc":
                config = replace(config, axes={a: replace(ac, sections={
                    **ac.sections, "mpc": replace(ac.sections["mpc"], solver=args.solver)})
                    for a, ac in config.axes.items()})
            m = validate(axis, config, scenario)  # the tuner's own validation run (offline simulator)
            rows[f"{scenario}/{cfg}"] = {"status": m["status"], **{k: float(m[k]) for k in VALIDATION_KEYS}}
            lines.append(f"| {cfg} | {m['status']} | {m['MEAE']:.3e} | {m['SDAE']:.3e} | {m['ITAE']:.3e} | "
                         f"{m['IAE']:.3e} | {m['max_abs_error']:.3e} | {m['rms_current_A'] * 1e3:.2f} | "
                         f"{m['peak_current_A'] * 1e3:.2f} |")
        lines.append("")
    text = "\n".join(lines)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        stem = f"validation_{args.solver}" if args.solver else "validation"
        (out / f"{stem}.md").write_text(text)
        (out / f"{stem}.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
