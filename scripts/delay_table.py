#!/usr/bin/env python3
"""Offline acceptance table of the delay compensation (SPEC 4.5; README "Sensor delay").

For each scenario (paper_slew, paper_pitch, bolt_pattern) and each sensor delay (0, 2, 5, 10,
20 ms at Ts = 1 ms, the plant's ``sensors.delay_periods``), runs the shipped controller
(pltv_mpc) uncompensated (the controller does not know the delay) and compensated
(``delay.measurement_periods`` = the plant's delay), and, at the ``--mismatch`` delays (5 and
10 ms), compensated with the delay parameter wrong by -50 % and +50 % (rounded to whole
periods). Prints one Markdown table: loop status, MEAE per axis and the worst peak-to-peak of
the true position over the last 5 s of a hold (a limit cycle shows there; bolt_pattern's 4 s
dwells are shorter, see its settle column).

    python scripts/delay_table.py [--config pltv_mpc] [--delays 0 2 5 10 20] [--mismatch 5 10]
                                  [--scenarios ...] [--out FILE]
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace

import numpy as np
from drillarm_bringup.metrics import dwell_end_errors
from drillarm_control.configs import ControllerConfig, load_config
from drillarm_control.delay import DelayParams
from drillarm_plant.scenarios import load_scenario
from drillarm_sim.simulate import SimResult, hold_windows, simulate

SCENARIOS = ("paper_slew", "paper_pitch", "bolt_pattern")
DELAYS_MS = (0, 2, 5, 10, 20)
MISMATCH_MS = (5, 10)
SETTLE_S = 1.0
"""bolt_pattern: a hole counts as settled when |r - y| over the last SETTLE_S of its dwell stays
below the tolerance of :func:`settle_tolerance`."""
PERIOD_S = 0.001


def with_delay(config: ControllerConfig, measurement_periods: int, compensate: bool = True,
               command_periods: int = 0) -> ControllerConfig:
    """``config`` with the delay section of every axis replaced."""
    axes = {}
    for a, ac in config.axes.items():
        dp = replace(ac.sections.get("delay", DelayParams()), measurement_periods=measurement_periods,
                     command_periods=command_periods, compensate=compensate).validate()
        axes[a] = replace(ac, sections={**ac.sections, "delay": dp})
    return replace(config, axes=axes)


def run(scenario: str, config: ControllerConfig, sensor_delay: int) -> SimResult:
    sc = load_scenario(scenario)
    sp = replace(sc.sensor_params(), delay_periods=int(sensor_delay))
    return simulate(sc, config, sensor_params=sp, period_s=PERIOD_S)


def settle_tolerance(scenario, axis: str) -> float:
    """Settled at a hole: within 10 sensor counts + 5 noise sigma of it (rad or m), the
    resolution of what the controller can see (SPEC 2.6; encoder 2 pi / 2^bits on the gear shaft)."""
    sp = load_scenario(scenario).sensor_params()
    if axis == "slew":
        res = 2.0 * np.pi / 2 ** sp.encoder_bits if sp.encoder_bits else 0.0
        sig = sp.encoder_noise_rad
    else:
        res, sig = sp.displacement_resolution_m, sp.displacement_noise_m
    return 10.0 * res + 5.0 * sig


def dwell_errors(res: SimResult, axis: str, settle_s: float = SETTLE_S) -> list[float]:
    """max |r - y| over the last ``settle_s`` of every dwell, rad or m (metrics.dwell_end_errors)."""
    tr = res.axes[axis]
    return dwell_end_errors(tr.t, tr.r, tr.y, settle_s)


def hold_peak_to_peak(res: SimResult, axis: str) -> list[float]:
    """Peak-to-peak of the true position over the last 5 s of every hold, rad or m."""
    tr = res.axes[axis]
    out = []
    for (t0, t1) in hold_windows(tr):
        sel = (tr.t >= t0) & (tr.t <= t1)
        out.append(float(np.ptp(tr.y[sel])))
    return out


@dataclass
class Row:
    scenario: str
    delay_ms: int
    mode: str
    model_periods: int
    statuses: dict
    meae: dict
    hold_pp: dict
    dwell: dict


def table(config_name: str = "pltv_mpc", delays_ms=DELAYS_MS, scenarios=SCENARIOS,
          mismatch_ms=MISMATCH_MS, log=None) -> list[Row]:
    base = load_config(config_name)
    rows = []
    for sc in scenarios:
        for dms in delays_ms:
            d = int(round(dms * 1e-3 / PERIOD_S))
            cases = [("uncompensated", with_delay(base, d, compensate=False), 0),
                     ("compensated", with_delay(base, d), d)]
            if dms in mismatch_ms and d > 0:
                for f, label in ((0.5, "model -50 %"), (1.5, "model +50 %")):
                    dm = int(round(f * d))
                    cases.append((label, with_delay(base, dm), dm))
            for mode, cfg, dm in cases:
                if d == 0 and mode == "uncompensated":
                    continue            # identical to compensated at d = 0 (the bit-identity test)
                res = run(sc, cfg, d)
                row = Row(sc, dms, mode, dm, {a: tr.status for a, tr in res.axes.items()},
                          {a: tr.metrics["MEAE"] for a, tr in res.axes.items()},
                          {a: hold_peak_to_peak(res, a) for a in res.axes},
                          {a: dwell_errors(res, a) for a in res.axes})
                rows.append(row)
                if log is not None:
                    log(format_row(row))
    return rows


def format_row(r: Row) -> str:
    axes = list(r.meae)
    st = ", ".join(f"{a} {r.statuses[a]}" for a in axes)
    me = ", ".join(f"{a} {r.meae[a]:.2e}" for a in axes)
    pp = ", ".join(f"{a} {max(r.hold_pp[a]):.1e}" for a in axes if r.hold_pp[a]) or "-"
    if r.scenario == "bolt_pattern":
        settled = ", ".join(f"{a} {sum(e <= settle_tolerance(r.scenario, a) for e in r.dwell[a])}/"
                            f"{len(r.dwell[a])} (worst {max(r.dwell[a]):.1e})" for a in axes)
    else:
        settled = "-"
    return f"| {r.scenario} | {r.delay_ms} | {r.mode} | {r.model_periods} | {st} | {me} | {pp} | {settled} |"


HEADER = ("| scenario | sensor delay ms | controller | model d | status | MEAE (rad / m) | "
          "worst hold p-p (rad / m) | holes settled (worst end-of-dwell abs(e)) |\n"
          "|---|---|---|---|---|---|---|---|")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="pltv_mpc")
    ap.add_argument("--delays", type=int, nargs="+", default=list(DELAYS_MS), help="sensor delays, ms")
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--mismatch", type=int, nargs="*", default=list(MISMATCH_MS),
                    help="sensor delays (ms) with the -50 %% / +50 %% model rows")
    ap.add_argument("--out", default=None, help="also write the table to this file")
    args = ap.parse_args(argv)
    print(HEADER, flush=True)
    rows = table(args.config, args.delays, args.scenarios, args.mismatch,
                 log=lambda s: print(s, flush=True))
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(HEADER + "\n" + "\n".join(format_row(r) for r in rows) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
