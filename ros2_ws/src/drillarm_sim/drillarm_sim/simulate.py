"""Offline closed loop: drillarm_plant.Plant + controllers + scenario (deterministic).

The loop is :class:`drillarm_sim.closed_loop.ClosedLoop` (its docstring states the contract the ROS
graph in lockstep reproduces bit for bit); this module records every signal of it and computes
the SPEC 6 metrics.

CLI: ``ros2 run drillarm_sim simulate --scenario paper_slew --controller pltv_mpc``
prints the SPEC 6 metrics per axis (currents in mA in the printed table only).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from drillarm_bringup.metrics import compute_metrics
from drillarm_control.configs import load_config, make_controller
from drillarm_msgs_py.diagnostics import ControllerStatus

from .closed_loop import ClosedLoop


@dataclass
class AxisTrace:
    """Time series of one axis, one sample per control period (SI units)."""

    t: np.ndarray
    """Sample times t_k, s."""
    r: np.ndarray
    """Reference at t_k, rad or m."""
    y: np.ndarray
    """True position at t_k, rad or m."""
    y_meas: np.ndarray
    """Measured position at t_k, rad or m."""
    u: np.ndarray
    """Commanded current for [t_k, t_k+Ts], A."""
    u_applied: np.ndarray
    """Current at the valve after the plant's clamp, A."""
    z: np.ndarray
    """ESO state z1..z4 after the update at t_k (N x 4; NaN for controllers without ESO)."""
    load: np.ndarray
    """True external load at t_k: T_w in N m (slew) or F_dist in N (pitch)."""
    p1: np.ndarray
    """True chamber pressure 1 at t_k, Pa."""
    p2: np.ndarray
    """True chamber pressure 2 at t_k, Pa."""
    v: np.ndarray
    """True velocity at t_k, rad/s or m/s."""
    solve_time_s: np.ndarray
    """Wall time of each controller step, s (diagnostic only)."""
    osqp_solve_time_s: np.ndarray
    """OSQP's own solve time per step, s (0 for baselines)."""
    holding: np.ndarray
    """Standstill hold active at t_k (bool)."""
    status: str = "ok"
    """'ok', 'unstable' or 'limit_cycle': see :func:`axis_status`."""
    fallbacks: int = 0
    """MPC solves that were not applied (fallback to the shifted plan or hold)."""
    metrics: dict = field(default_factory=dict)
    """SPEC 6 metrics (compute_metrics on t, r, y, u) incl. u/du violation counts."""


@dataclass
class SimResult:
    """Result of one offline run."""

    scenario: str
    config: str
    period_s: float
    axes: dict
    """Axis name -> AxisTrace."""
    wall_s: float
    """Wall time of the loop, s."""

    @property
    def real_time_factor(self) -> float:
        n = next(iter(self.axes.values())).t.size
        return n * self.period_s / self.wall_s if self.wall_s > 0 else float("inf")


#: Margin of the divergence rules of :func:`axis_status`, as a fraction of the axis range.
DIVERGENCE_MARGIN = 0.1
#: A position within this fraction of the axis range from a hard stop touches it.
STOP_CONTACT = 1e-3


def axis_status(t: np.ndarray, r: np.ndarray, y: np.ndarray, y_min: float, y_max: float,
                monitor_fired: bool = False, holds: list[tuple[float, float]] | None = None) -> str:
    """Loop status of one axis run (SPEC 6 reporting); errors in rad or m, t in s.

    'unstable' when any of:
      - the controller's divergence monitor fired, or y / r has a non-finite sample;
      - max |r - y| > (max r - min r) + m, with m = DIVERGENCE_MARGIN (y_max - y_min): the
        position is farther from the reference than the reference itself ever travelled, plus a
        margin. A loop that only lags, or overshoots by less than m, cannot get there: a step's
        first sample has |e| = the step height <= the excursion (the earlier rule, max |e| >
        excursion, sat exactly at that boundary on step_slew / step_pitch);
      - y touches a hard stop (within STOP_CONTACT of the range from y_min or y_max) while the
        reference stays more than m / 2 away from that stop over the whole run: the loop ran the
        axis into the stop (paper_slew starts 0.2 rad = m from the 0 rad stop, paper_pitch
        20 mm from its 0 m stop).
    'limit_cycle' when in the last 5 s of some hold (``holds``, default :func:`hold_windows`) the
    position moves peak-to-peak more than 10 % of the reference excursion. Else 'ok'.
    """
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    if monitor_fired or not (np.all(np.isfinite(r)) and np.all(np.isfinite(y))):
        return "unstable"
    rng = float(y_max - y_min)
    m = DIVERGENCE_MARGIN * rng
    excursion = float(np.max(r) - np.min(r)) if r.size else 0.0
    if r.size and float(np.max(np.abs(r - y))) > excursion + m:
        return "unstable"
    touch = STOP_CONTACT * rng
    if r.size and ((np.min(y) <= y_min + touch and np.min(r) - y_min > 0.5 * m)
                   or (np.max(y) >= y_max - touch and y_max - np.max(r) > 0.5 * m)):
        return "unstable"
    if holds is None:
        holds = _hold_windows_of(np.asarray(t, dtype=float), r)
    if excursion > 0:
        for (h0, h1) in holds:
            sel = (t >= h0) & (t <= h1)
            if np.ptp(y[sel]) > 0.1 * excursion:
                return "limit_cycle"
    return "ok"


def simulate(scenario, config, plant_params=None, *, period_s: float = 0.001, seed: int = 0,
             duration_s: float | None = None, sensor_params=None, controllers: dict | None = None,
             axes: tuple[str, ...] | None = None) -> SimResult:
    """Run ``scenario`` (name, path or Scenario) under ``config`` (name, path or parsed).

    ``plant_params``: nominal PlantParams of the plant *and* the controller model (the
    scenario's scale factors make the plant off-nominal). ``controllers`` may pass ready
    controllers per axis (e.g. from a tuner); ``axes`` restricts the run to some axes of the
    scenario (the plant still simulates all of them, the others at 0 A).
    """
    from drillarm_plant.plant import Plant
    from drillarm_plant.scenarios import load_scenario

    sc = load_scenario(scenario)
    cfg = load_config(config) if controllers is None else None
    plant = Plant(plant_params, sc, sensor_params=sensor_params, seed=seed, period_s=period_s)
    run_axes = tuple(a for a in plant.axes if axes is None or a in axes)
    period_ns = plant.period_ns
    ts = plant.period_s
    dur = sc.duration_s if duration_s is None else float(duration_s)
    n = int(round(dur / ts))
    ctrls = {}
    for a in run_axes:
        ctrls[a] = controllers[a] if controllers is not None else make_controller(
            a, cfg, plant_params=plant_params, period_s=ts)
    loop = ClosedLoop(plant, ctrls)
    # One row of Python floats per period and axis, made into columns after the run: one list
    # append per sample is much cheaper than a numpy scalar store per field (hot path).
    cols = ("r", "y", "y_meas", "u", "load", "p1", "p2", "v", "st", "ost")
    rows = {a: [] for a in run_axes}
    zrec = {a: np.full((n, 4), np.nan) for a in run_axes}
    hold = {a: np.zeros(n, dtype=bool) for a in run_axes}
    u_applied = {a: np.zeros(n) for a in run_axes}
    unstable = dict.fromkeys(run_axes, False)
    per_axis = tuple((a, ctrls[a], rows[a].append, zrec[a], hold[a]) for a in run_axes)

    def record(k, meas, refs, currents):
        truth = plant.truth()
        for a, c, append, za, ha in per_axis:
            d = c.diagnostics
            tr = truth[a]
            append((float(refs[a][0]), tr["position"], meas[a].position, currents[a], tr["external_load"],
                    tr["p1"], tr["p2"], tr["velocity"], d.solve_time_s, d.qp_solve_time_s))
            if d.has_z:
                za[k] = d.z
            ha[k] = d.holding
            if d.status == ControllerStatus.UNSTABLE:
                unstable[a] = True

    def after(k):
        for a in run_axes:
            u_applied[a][k] = plant.applied_current[a]

    t_wall = time.perf_counter()
    loop.run(n, record, after)
    wall = time.perf_counter() - t_wall
    rec = {}
    for a in run_axes:
        table = np.array(rows[a], dtype=float).reshape(-1, len(cols))
        rec[a] = {c: np.ascontiguousarray(table[:, i]) for i, c in enumerate(cols)}
        rec[a]["u_applied"] = u_applied[a]
    t = (np.arange(n, dtype=np.int64) * period_ns) * 1e-9
    out = {}
    u_max = plant.nominal_params.valve.u_max
    for a in run_axes:
        ra = rec[a]
        c = ctrls[a]
        du_max = getattr(getattr(c, "mpc", None), "params", None)
        du_max = du_max.du_max if du_max is not None else 0.005
        met = compute_metrics(t, ra["r"], ra["y"], ra["u"], u_max=u_max, du_max=du_max, period_s=ts)
        lo, hi = axis_range(plant.nominal_params, a)
        status = axis_status(t, ra["r"], ra["y"], lo, hi, monitor_fired=unstable[a])
        fallbacks = int(getattr(getattr(c, "mpc", None), "fallbacks", 0))
        out[a] = AxisTrace(t=t, r=ra["r"], y=ra["y"], y_meas=ra["y_meas"], u=ra["u"],
                           u_applied=ra["u_applied"],
                           z=zrec[a], load=ra["load"], p1=ra["p1"], p2=ra["p2"], v=ra["v"],
                           solve_time_s=ra["st"], osqp_solve_time_s=ra["ost"], holding=hold[a],
                           status=status, fallbacks=fallbacks, metrics=met)
    name = cfg.name if cfg is not None else "custom"
    return SimResult(scenario=sc.name, config=name, period_s=ts, axes=out, wall_s=wall)


def axis_range(params, axis: str) -> tuple[float, float]:
    """Hard stops of an axis (SPEC 2.3, 2.4): gear angle theta_min..theta_max, rad; stroke 0..L, m."""
    if axis == "slew":
        return float(params.slew.theta_min), float(params.slew.theta_max)
    return 0.0, float(params.pitch.L)


def hold_windows(trace: AxisTrace, last_s: float = 5.0) -> list[tuple[float, float]]:
    """(start, end) of the last ``last_s`` seconds of every hold (reference constant, length >= last_s)."""
    return _hold_windows_of(trace.t, trace.r, last_s)


def _hold_windows_of(t: np.ndarray, r: np.ndarray, last_s: float = 5.0) -> list[tuple[float, float]]:
    still = np.concatenate([[False], np.diff(r) == 0.0])
    out = []
    k = 0
    n = r.size
    while k < n:
        if still[k]:
            j = k
            while j + 1 < n and still[j + 1]:
                j += 1
            if t[j] - t[k] >= last_s:
                out.append((float(t[j] - last_s), float(t[j])))
            k = j + 1
        else:
            k += 1
    return out


def format_metrics(res: SimResult) -> str:
    """Markdown table of the metrics per axis (currents in mA for humans)."""
    lines = [f"scenario {res.scenario}, controller {res.config}, RTF {res.real_time_factor:.1f}x",
             "| axis | status | MEAE | SDAE | ITAE | IAE | max err | final err | RMS u mA | peak u mA | "
             "u viol | du viol | fallbacks |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for a, tr in res.axes.items():
        m = tr.metrics
        lines.append(f"| {a} | {tr.status} | {m['MEAE']:.4e} | {m['SDAE']:.4e} | {m['ITAE']:.4e} "
                     f"| {m['IAE']:.4e} | {m['max_abs_error']:.4e} | {m['final_abs_error']:.3e} "
                     f"| {m['rms_current_A'] * 1e3:.3f} | {m['peak_current_A'] * 1e3:.3f} "
                     f"| {m.get('u_violations', 0)} | {m.get('du_violations', 0)} | {tr.fallbacks} |")
        for (t0, t1) in hold_windows(tr):
            sel = (tr.t >= t0) & (tr.t <= t1)
            pp = np.ptp(tr.y[sel])
            lines.append(f"|   hold [{t0:.1f}, {t1:.1f}] s | p-p {pp:.3e} | | | | | | | | | | | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Offline closed loop (plant + controller + scenario).")
    ap.add_argument("--scenario", default="paper_slew")
    ap.add_argument("--controller", default="pltv_mpc", help="configuration name or YAML path")
    ap.add_argument("--period", type=float, default=0.001, help="control period, s")
    ap.add_argument("--duration", type=float, default=None, help="override the scenario duration, s")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        res = simulate(args.scenario, args.controller, period_s=args.period, duration_s=args.duration,
                       seed=args.seed)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_metrics(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
