"""Bag analysis: time series, SPEC 6 metrics, tables, scores.json, report.md and plots.

    ros2 run drillarm_bringup analyze BAG [BAG ...] --out DIR [--no-plots]

Reading: the MCAP file(s) of the bag folder through ``mcap``'s reader (a bag whose recorder
was killed is streamed up to its last complete chunk), each message decoded by ``rosbags``
with the types parsed from the bag's own ``ros2msg`` schemas (self-describing bags);
field mapping through ``drillarm_msgs_py.conversions``.

Time base and alignment (``load_run``): the sample grid of an axis is the set of
``ground_truth`` stamps (the plant publishes one per period). Every other per-axis topic is
matched to it by its ``header.stamp`` exactly (the contract stamps every message with the
sample time it belongs to; a command carries the stamp of the sample it answers). If fewer
than half of a topic's stamps fall on the grid (a realtime run whose controller stamps with
its own clock), the latest message at or before each grid stamp is taken instead and the
axis' ``alignment`` says so. A sample without a match is NaN. ``t = (stamp - stamp_0) 1e-9``
with ``stamp_0`` the first ground-truth stamp of the run (0 in lockstep, so ``t`` is the
scenario time).

Metrics per axis (``drillarm_bringup.metrics.compute_metrics``): ``e = r - y`` with ``r`` the
reference the controller tracked and ``y`` the **true** position (ground truth), ``u`` the
**commanded** valve current; samples where any of the three is missing are left out (their
count is reported) and the ZOH rule holds the previous sample over the gap. Violations are
counted against ``u_max`` (drillarm_plant ValveParams) and ``du_max`` = 5 mA/period (SPEC 4.2).

An axis is scored only when the bag has its reference and ground truth and the scenario
moves it (its reference per the scenario file; for a bag naming no known scenario, the
recorded reference: ``max r > min r``); others are left out of scores.json (named in
report.md).

Latency (report only; needs the recorder's receive times: the bag's log_time, the time the
middleware at the recorder received the message, not when Python took it), over the samples
answered (the
first command stamped with a sensor sample's stamp; repeated commands are left out):
``turnaround`` = receive time of the command minus receive time of the sensor sample it
answers (both taken by the recorder, so one clock: controller reaction as seen on the graph,
any mode); ``command_latency`` = receive time of the command minus the stamp of the sample it
answers, only for ``realtime`` runs (wall-clock stamps; in lockstep stamps are sim time). The
stamps are the nominal sample times, so when the plant publishes late the command latency
includes that lag.

Controller diagnostics: every numeric value of every DiagnosticStatus on /diagnostics, per
status name and key: last, median, p99 and max over the diagnostics messages (so a windowed
value such as a solve time gives the median/p99 of its windows).

Re-running on the same bag gives identical numbers (deterministic ordering, no clocks).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from drillarm_msgs_py import conversions, topics, types
from drillarm_msgs_py.diagnostics import (
    CONTROLLER_PREFIX,
    PLANT_STATUS,
    RECORDER_STATUS,
    ControllerStatus,
    controller_status,
    plant_axis_status,
)

from . import bag as baglib
from .metrics import METRIC_KEYS, compute_metrics

DU_MAX_A = 0.005
"""Per-period current-change limit for the violation count, A (SPEC 4.2, chosen)."""


def _u_max() -> float:
    from drillarm_description.params import ValveParams
    return ValveParams().u_max


@dataclass
class AxisData:
    """One axis of one run on its sample grid (SI units; NaN where a sample is missing)."""

    stamp_ns: np.ndarray
    """Sample stamps (ground truth), int64 ns."""
    t: np.ndarray
    """Time since the first sample, s."""
    r: np.ndarray
    """Reference position the controller tracked, rad or m."""
    r_dot: np.ndarray
    """Reference velocity, rad/s or m/s."""
    y: np.ndarray
    """True position, rad or m."""
    v: np.ndarray
    """True velocity, rad/s or m/s."""
    y_meas: np.ndarray
    """Measured position (sensor topic), rad or m."""
    u: np.ndarray
    """Commanded valve current (valve_current topic), A."""
    u_applied: np.ndarray
    """Current at the valve after the plant's clamp (ground truth), A."""
    load: np.ndarray
    """True external load: N m (slew) or N (pitch)."""
    p1: np.ndarray
    p2: np.ndarray
    """True chamber pressures, Pa."""
    p1_meas: np.ndarray
    p2_meas: np.ndarray
    """Measured chamber pressures (pressure topic), Pa."""
    z: np.ndarray
    """ESO state z1..z4 (N x 4)."""
    alignment: dict[str, str] = field(default_factory=dict)
    """Topic kind -> 'exact' | 'asof' | 'missing'."""
    missing: dict[str, int] = field(default_factory=dict)
    """Topic kind -> grid samples without a message."""

    def moves(self) -> bool:
        r = self.r[np.isfinite(self.r)]
        return r.size > 0 and float(np.max(r) - np.min(r)) > 0.0


@dataclass
class RunData:
    """What ``load_run`` extracts from one bag."""

    bag: Path
    scenario: str
    controller: str
    mode: str
    period_s: float
    axes: dict[str, AxisData]
    """Axes with ground truth in the bag."""
    message_counts: dict[str, int]
    finished: bool
    """False when the MCAP file has no summary (recorder killed)."""
    diagnostics: dict[str, dict[str, dict[str, float]]]
    """Status name -> key -> {last, median, p99, max} (numeric values only)."""
    monitor_fired: dict[str, bool]
    """Axis -> the controller reported ``controller_status: unstable`` (its divergence monitor) in
    some /diagnostics message."""
    latency: dict[str, dict[str, float]]
    """Axis -> {turnaround_median_s, turnaround_p99_s[, command_latency_median_s, ..._p99_s], n}."""
    metadata: dict[str, str]


# --- decoding ---------------------------------------------------------------------------------
def _typestore(mcap_paths: Sequence[Path]):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    defs: dict[str, Any] = {}
    for p in mcap_paths:
        for name, (enc, text) in baglib.read_schemas(p).items():
            if enc == "ros2msg" and name not in defs:
                defs.update(get_types_from_msg(text, name))
    missing = set(types.TYPE_NAMES.values()) - set(defs)
    if missing:  # a bag without schemas for some type: fall back to the Jazzy definitions
        jazzy = get_typestore(Stores.ROS2_JAZZY)
        for name in missing:
            defs.setdefault(name, jazzy.fielddefs[name])
    store.register(defs)
    return store


def _stamp_ns(msg) -> int:
    st = msg.clock if hasattr(msg, "clock") else msg.header.stamp
    return int(st.sec) * conversions.NS_PER_S + int(st.nanosec)


@dataclass
class _Series:
    stamps: list[int] = field(default_factory=list)
    recv: list[int] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)


def _value(kind: str, msg) -> Any:
    if kind == "sensor":
        return conversions.sensor_value(msg)
    if kind == "pressure":
        return conversions.pressure_values(msg)
    if kind == "valve_current":
        return conversions.valve_current_value(msg)
    if kind == "reference":
        return conversions.reference_values(msg)
    vals = conversions.named_vector_values(msg)
    fields = types.GROUND_TRUTH_FIELDS if kind == "ground_truth" else types.ESTIMATE_FIELDS
    return tuple(float(vals.get(f, math.nan)) for f in fields)


def _align(grid: np.ndarray, s: _Series, width: int) -> tuple[np.ndarray, str, int]:
    """Values of ``s`` on ``grid`` (N x width, NaN where missing), the mode and missing count."""
    out = np.full((grid.size, width), np.nan)
    if not s.stamps:
        return out, "missing", grid.size
    st = np.asarray(s.stamps, dtype=np.int64)
    vals = np.asarray(s.values, dtype=float).reshape(len(s.values), width)
    order = np.argsort(st, kind="stable")
    st, vals = st[order], vals[order]
    first = np.ones(st.size, dtype=bool)
    first[1:] = st[1:] != st[:-1]  # a repeated stamp: keep its first message
    st, vals = st[first], vals[first]
    idx = np.searchsorted(st, grid)
    hit = idx < st.size
    hit[hit] = st[idx[hit]] == grid[hit]
    if np.count_nonzero(np.isin(st, grid)) >= 0.5 * st.size:
        out[hit] = vals[idx[hit]]
        return out, "exact", int(grid.size - np.count_nonzero(hit))
    j = np.searchsorted(st, grid, side="right") - 1  # latest at or before the grid stamp
    ok = j >= 0
    out[ok] = vals[j[ok]]
    return out, "asof", int(grid.size - np.count_nonzero(ok))


def _quantiles(x: Sequence[float]) -> dict[str, float]:
    a = np.asarray(x, dtype=float)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(np.max(a))}


def _monitor_fired(diag: list[Any]) -> dict[str, bool]:
    """Axis -> did any ``controller_node/<axis>`` status say ``controller_status: unstable``."""
    out: dict[str, bool] = {}
    for arr in diag:
        for st in arr.status:
            if st.name.startswith(CONTROLLER_PREFIX):
                axis = st.name[len(CONTROLLER_PREFIX):]
                status = conversions.diagnostic_values(st).get("controller_status")
                fired = status == ControllerStatus.UNSTABLE
                out[axis] = out.get(axis, False) or fired
    return out


def _diag_summary(diag: list[Any]) -> dict[str, dict[str, dict[str, float]]]:
    acc: dict[str, dict[str, list[float]]] = {}
    for arr in diag:
        for st in arr.status:
            for k, v in conversions.diagnostic_values(st).items():
                try:
                    f = float(v)
                except ValueError:
                    continue
                if math.isfinite(f):
                    acc.setdefault(st.name, {}).setdefault(k, []).append(f)
    return {name: {k: {"last": vals[-1], **_quantiles(vals)} for k, vals in sorted(keys.items())}
            for name, keys in sorted(acc.items())}


def _run_metadata(bag_dir: Path, mcaps: Sequence[Path]) -> dict[str, str]:
    meta: dict[str, str] = {}
    if (bag_dir / "metadata.yaml").is_file():
        meta.update(baglib.read_metadata(bag_dir).get("custom_data") or {})
    for p in mcaps:
        meta.update(baglib.mcap_metadata(p).get("drillarm", {}))
    return meta


def load_run(bag_dir: Path | str) -> RunData:
    """Read one bag folder into aligned per-axis time series (see the module docstring).

    Raises FileNotFoundError / ValueError with the reason for a folder that is not a
    readable drillarm bag."""
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise FileNotFoundError(f"{bag_dir}: no such bag folder")
    mcaps = baglib.mcap_files(bag_dir)
    missing_files = [p for p in mcaps if not p.is_file()]
    if missing_files:
        raise FileNotFoundError(f"{bag_dir}: missing MCAP file(s) {[p.name for p in missing_files]}")
    store = _typestore(mcaps)
    meta = _run_metadata(bag_dir, mcaps)
    series: dict[tuple[str, str], _Series] = {}
    counts: dict[str, int] = {}
    diag: list[Any] = []
    for m in baglib.iter_raw(bag_dir, log_time_order=False):  # file order: every series is sorted by stamp
        counts[m.topic] = counts.get(m.topic, 0) + 1
        try:
            kind = types.kind_of(m.topic)
        except ValueError:
            continue  # a foreign topic in the bag
        if kind == "clock":
            continue
        msg = store.deserialize_cdr(m.data, m.type or types.TYPE_NAMES[kind])
        if kind == "diagnostics":
            diag.append(msg)
            continue
        if kind not in types.PERIODIC_KINDS:
            continue  # trajectories and their status: events, not signals on the sample grid
        s = series.setdefault((types.axis_of(m.topic), kind), _Series())
        s.stamps.append(_stamp_ns(msg))
        s.recv.append(m.log_time_ns)
        s.values.append(_value(kind, msg))
    if not counts:
        raise ValueError(f"{bag_dir}: the bag holds no messages")

    mode = meta.get("mode", "")
    axes: dict[str, AxisData] = {}
    latency: dict[str, dict[str, float]] = {}
    axis_names = [a for a in topics.AXES if (a, "ground_truth") in series]
    stamp0 = min((min(series[(a, "ground_truth")].stamps) for a in axis_names), default=0)
    for a in axis_names:
        gt_s = series[(a, "ground_truth")]
        grid = np.unique(np.asarray(gt_s.stamps, dtype=np.int64))
        cols: dict[str, np.ndarray] = {}
        align: dict[str, str] = {}
        miss: dict[str, int] = {}
        for kind, width in (("ground_truth", len(types.GROUND_TRUTH_FIELDS)), ("reference", 2), ("sensor", 1),
                            ("pressure", 2), ("valve_current", 1), ("estimate", len(types.ESTIMATE_FIELDS))):
            cols[kind], align[kind], miss[kind] = _align(grid, series.get((a, kind), _Series()), width)
        g = {f: cols["ground_truth"][:, i] for i, f in enumerate(types.GROUND_TRUTH_FIELDS)}
        axes[a] = AxisData(
            stamp_ns=grid, t=(grid - stamp0) * 1e-9, r=cols["reference"][:, 0], r_dot=cols["reference"][:, 1],
            y=g["position"], v=g["velocity"], y_meas=cols["sensor"][:, 0], u=cols["valve_current"][:, 0],
            u_applied=g["applied_current"], load=g["external_load"], p1=g["p1"], p2=g["p2"],
            p1_meas=cols["pressure"][:, 0], p2_meas=cols["pressure"][:, 1], z=cols["estimate"],
            alignment=align, missing=miss)
        latency[a] = _latency(series.get((a, "sensor")), series.get((a, "valve_current")), mode)
    period = float(meta.get("period_s", "nan")) if meta.get("period_s") else math.nan
    if not math.isfinite(period) and axes:
        d = np.diff(next(iter(axes.values())).stamp_ns)
        period = float(np.median(d)) * 1e-9 if d.size else math.nan
    return RunData(bag=bag_dir, scenario=meta.get("scenario", "") or "unknown",
                   controller=meta.get("controller", "") or "unknown", mode=mode or "unknown",
                   period_s=period, axes=axes, message_counts=dict(sorted(counts.items())),
                   finished=all(baglib.is_finished(p) for p in mcaps), diagnostics=_diag_summary(diag),
                   monitor_fired=_monitor_fired(diag),
                   latency={a: v for a, v in latency.items() if v}, metadata=meta)


def _latency(sensor: _Series | None, cmd: _Series | None, mode: str) -> dict[str, float]:
    """Per sample answered: the first command stamped with a sensor sample's stamp. Repeats
    (a realtime controller sends 0 A every tick with the last stamp while its input is stale,
    e.g. after the plant has ended) answer nothing new and would only measure the outage."""
    if not sensor or not cmd or not cmd.stamps:
        return {}
    sensor_recv: dict[int, int] = {}
    for s, r in zip(sensor.stamps, sensor.recv, strict=True):
        sensor_recv.setdefault(s, r)
    answers: dict[int, int] = {}
    for s, r in zip(cmd.stamps, cmd.recv, strict=True):
        if s in sensor_recv:
            answers.setdefault(s, r)
    turn = [(r - sensor_recv[s]) * 1e-9 for s, r in answers.items()]
    out: dict[str, float] = {}
    if turn:
        q = _quantiles(turn)
        out.update(turnaround_median_s=q["median"], turnaround_p99_s=q["p99"], turnaround_max_s=q["max"],
                   n=float(len(turn)))
    if mode == "realtime" and answers:
        lat = [(r - s) * 1e-9 for s, r in answers.items()]
        q = _quantiles(lat)
        out.update(command_latency_median_s=q["median"], command_latency_p99_s=q["p99"],
                   command_latency_max_s=q["max"])
    return out


# --- scoring ----------------------------------------------------------------------------------
def axis_metrics(ax: AxisData, period_s: float | None = None) -> tuple[dict[str, float], dict[str, Any]]:
    """(the 8 SPEC 6 metrics, details: violations and sample counts) of one axis."""
    ok = np.isfinite(ax.r) & np.isfinite(ax.y) & np.isfinite(ax.u)
    if not np.any(ok):
        raise ValueError("no sample has reference, true position and command together")
    p = period_s if period_s and math.isfinite(period_s) else None
    m = compute_metrics(ax.t[ok], ax.r[ok], ax.y[ok], ax.u[ok], u_max=_u_max(), du_max=DU_MAX_A, period_s=p)
    core = {k: m[k] for k in METRIC_KEYS}
    details = {"samples": int(ax.t.size), "samples_scored": int(np.count_nonzero(ok)),
               "u_violations": m["u_violations"], "du_violations": m["du_violations"],
               "missing": dict(ax.missing), "alignment": dict(ax.alignment)}
    return core, details


def scenario_moves(name: str) -> dict[str, bool] | None:
    """Axis -> does the scenario's reference move it (from the scenario file, SPEC 5); None when
    ``name`` is not a known scenario."""
    try:
        from drillarm_plant.scenarios import load_scenario
        sc = load_scenario(name)
    except Exception:  # noqa: BLE001 - unknown/synthetic scenario: decide from the recorded data
        return None
    t = np.linspace(0.0, sc.duration_s, 4001)
    return {a: bool(np.ptp(np.asarray(ax.reference(t)[0], dtype=float)) > 0.0) for a, ax in sc.axes.items()}


def score_run(run: RunData) -> dict[str, Any]:
    """scores.json entry of one run (SI units). Axes the scenario does not move are left out
    (decided from the scenario file when the bag names a known scenario, else from the
    recorded reference), so a controller tracking a wrong, constant reference is still scored."""
    axes: dict[str, Any] = {}
    details: dict[str, Any] = {}
    left_out: dict[str, str] = {}
    moves = scenario_moves(run.scenario)
    for a, ax in run.axes.items():
        if not np.any(np.isfinite(ax.r)):
            left_out[a] = "no reference in the bag"
        elif moves is not None and not moves.get(a, False):
            left_out[a] = f"scenario {run.scenario} does not move it"
        elif moves is None and not ax.moves():
            left_out[a] = "the reference never moves"
        else:
            axes[a], details[a] = axis_metrics(ax, run.period_s)
    for a in topics.AXES:
        if a not in run.axes and a not in left_out:
            left_out[a] = "not in the bag"
    return {"scenario": run.scenario, "controller": run.controller, "mode": run.mode, "axes": axes,
            "bag": run.bag.name, "details": details, "left_out": left_out,
            "latency": run.latency, "timing": timing_summary(run), "diagnostics": run.diagnostics,
            "finished": run.finished}


def timing_summary(run: RunData) -> dict[str, Any]:
    """The real-time figures of a run from the nodes' final diagnostics: per axis the controller's
    deadline misses (samples not answered within a period), skipped samples and answered
    steps, and the plant's command latency (p50/p99/max, s: receipt at the plant minus the
    sample's due time; realtime); the plant's publication lateness (p50/p99/max, s), tick
    interval p99, wake lateness (p50/p99), late and skipped samples, overruns; the recorder's
    loss gaps. Empty for a bag without them."""
    d = run.diagnostics

    def last(name: str, key: str) -> float | None:
        v = d.get(name, {}).get(key)
        return None if v is None else v["last"]

    out: dict[str, Any] = {}
    for a in run.axes:
        c = controller_status(a)
        if c in d:
            out[a] = {k: last(c, k) for k in ("deadline_misses", "skipped_samples", "steps")}
        pa = plant_axis_status(a)
        if pa in d and "command_latency_p99_s" in d[pa]:  # stamp -> receipt at the plant (SPEC 9.1)
            out.setdefault(a, {}).update({k: last(pa, k) for k in (
                "command_latency_p50_s", "command_latency_p99_s", "command_latency_max_s")})
    if PLANT_STATUS in d:
        out["plant"] = {k: last(PLANT_STATUS, k) for k in (
            "publish_lateness_p50_s", "publish_lateness_p99_s", "publish_lateness_max_s",
            "tick_interval_p99_s", "wake_lateness_p50_s", "wake_lateness_p99_s", "late_samples",
            "skipped_samples", "overruns", "periods")}
    if RECORDER_STATUS in d:
        out["recorder_loss_gaps"] = last(RECORDER_STATUS, "loss_gaps")
    return out


def _f(v: float) -> str:
    return f"{v:.4e}" if math.isfinite(v) else "n/a"


def comparison_table(scores: Sequence[dict[str, Any]]) -> str:
    """Markdown tables in the layout of the paper's Tables 2-7, one per (scenario, axis)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for s in scores:
        for a in s["axes"]:
            groups.setdefault((s["scenario"], a), []).append(s)
    out: list[str] = []
    for (scn, a), rows in groups.items():
        u = topics.POSITION_UNITS[a]
        out += [f"### {scn}: {a}", "",
                f"| Control Method | MEAE ({u}) | SDAE ({u}) | ITAE ({u} s^2) | IAE ({u} s) "
                f"| max abs e ({u}) | final abs e ({u}) | RMS u (mA) | peak u (mA) |",
                "|---|---|---|---|---|---|---|---|---|"]
        for s in rows:
            m = s["axes"][a]
            label = s["controller"] + ("" if s["mode"] in ("lockstep", "unknown") else f" ({s['mode']})")
            out.append(f"| {label} | {_f(m['MEAE'])} | {_f(m['SDAE'])} | {_f(m['ITAE'])} | {_f(m['IAE'])} | "
                       f"{_f(m['max_abs_error'])} | {_f(m['final_abs_error'])} | "
                       f"{m['rms_current_A'] * 1e3:.3f} | {m['peak_current_A'] * 1e3:.3f} |")
        out.append("")
    if groups:
        out.append("ITAE is the true time-weighted integral of |e| (s since the start of the run); the "
                   "paper's \"ITAE\" column equals 40 x MEAE, i.e. the IAE of its 40 s runs: compare it "
                   "with the IAE column (SPEC 6). SDAE is the population standard deviation.")
    return "\n".join(out)


def report_markdown(scores: Sequence[dict[str, Any]], plots: dict[str, list[str]]) -> str:
    lines = ["# drillarm run analysis", "", comparison_table(scores), ""]
    for s in scores:
        unfinished = "" if s["finished"] else (
            " - **unfinished bag** (recorder killed; read to its last complete chunk). Indexed readers "
            f"(Foxglove, rosbag2) need its summary: `ros2 run drillarm_bringup repair {s['bag']}` writes a "
            f"finalised copy `{s['bag']}_repaired` beside it")
        head = f"scenario `{s['scenario']}`, controller `{s['controller']}`, mode `{s['mode']}`"
        lines += [f"## {s['bag']}", "", head + unfinished, ""]
        for a, why in s["left_out"].items():
            lines.append(f"- {a}: left out ({why})")
        for a, d in s["details"].items():
            miss = ", ".join(f"{k} {v}" for k, v in d["missing"].items() if v)
            lines.append(f"- {a}: {d['samples_scored']} of {d['samples']} samples scored; "
                         f"u limit violations {d['u_violations']}, du limit violations {d['du_violations']}"
                         + (f"; missing samples: {miss}" if miss else "")
                         + ("; aligned as-of" if "asof" in d["alignment"].values() else ""))
        tm = s.get("timing", {})
        pl = tm.get("plant") or {}
        if s["mode"] == "realtime" and pl.get("publish_lateness_p99_s") is not None:
            per_axis = "; ".join(f"{a} {v['deadline_misses']:.0f} deadline misses of {pl['periods']:.0f} "
                                 f"samples ({v['skipped_samples']:.0f} skipped)" for a, v in tm.items()
                                 if a in s["details"] and v.get("deadline_misses") is not None)
            ms = {k: pl[k] * 1e3 for k in ("publish_lateness_p50_s", "publish_lateness_p99_s",
                                           "publish_lateness_max_s", "tick_interval_p99_s")}
            lines.append(f"- real-time timing: {per_axis}; plant publication lateness p50 "
                         f"{ms['publish_lateness_p50_s']:.3f} ms, p99 {ms['publish_lateness_p99_s']:.3f} ms, "
                         f"max {ms['publish_lateness_max_s']:.3f} ms, tick interval p99 "
                         f"{ms['tick_interval_p99_s']:.3f} ms, overruns {pl['overruns']:.0f}")
        for a, lat in s["latency"].items():
            txt = (f"- {a} turnaround (command receipt - sensor receipt at the recorder): median "
                   f"{lat['turnaround_median_s'] * 1e3:.3f} ms, p99 {lat['turnaround_p99_s'] * 1e3:.3f} ms")
            if "command_latency_median_s" in lat:
                txt += (f"; command latency (receipt - sample stamp): median "
                        f"{lat['command_latency_median_s'] * 1e3:.3f} ms, "
                        f"p99 {lat['command_latency_p99_s'] * 1e3:.3f} ms")
            lines.append(txt)
        diag_rows = [(name, k, v) for name, keys in s["diagnostics"].items() for k, v in keys.items()
                     if name != RECORDER_STATUS or k in ("gaps", "late", "loss_gaps", "messages")]
        if diag_rows:
            lines += ["", "| diagnostics status | key | last | median | p99 | max |",
                      "|---|---|---|---|---|---|"]
            lines += [f"| {n} | {k} | {v['last']:.6g} | {v['median']:.6g} | {v['p99']:.6g} | {v['max']:.6g} |"
                      for n, k, v in diag_rows]
        lines.append("")
        for p in plots.get(s["bag"], []):
            lines += [f"![{p}]({p})", ""]
    return "\n".join(lines)


def _json_default(o: object) -> object:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def analyze(bags: Sequence[Path | str], out_dir: Path | str, plots: bool = True) -> list[dict[str, Any]]:
    """Score ``bags``; write scores.json, report.md and (optionally) PNG plots into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scores: list[dict[str, Any]] = []
    plot_files: dict[str, list[str]] = {}
    for b in bags:
        run = load_run(b)
        s = score_run(run)
        scores.append(s)
        if plots:
            from .plots import plot_run
            plot_files[s["bag"]] = [p.name for p in plot_run(run, out_dir)]
    payload: Any = scores[0] if len(scores) == 1 else scores
    (out_dir / "scores.json").write_text(json.dumps(payload, indent=2, default=_json_default) + "\n")
    (out_dir / "report.md").write_text(report_markdown(scores, plot_files))
    return scores


def repair_out(bag: Path) -> Path:
    """Where ``repair`` writes the finalised copy of ``bag`` by default."""
    from .repair import default_out

    return default_out(bag)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="analyze", description="Score drillarm bags (SPEC 6) and plot them.")
    ap.add_argument("bags", nargs="+", type=Path, help="bag folder(s)")
    ap.add_argument("--out", type=Path, required=True, help="output folder (scores.json, report.md, PNGs)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    args = ap.parse_args(argv)
    try:
        scores = analyze(args.bags, args.out, plots=not args.no_plots)
    except (OSError, ValueError) as exc:
        print(f"analyze: {exc}", file=sys.stderr)
        return 2
    print(comparison_table(scores))
    for b, s in zip(args.bags, scores, strict=True):
        if not s["finished"]:
            print(f"\n{b}: unfinished bag (its recorder was killed: no MCAP summary, no metadata.yaml); "
                  f"read up to its last complete chunk. Foxglove and rosbag2 need the summary; run\n"
                  f"    ros2 run drillarm_bringup repair {b}\n"
                  f"for a finalised copy ({repair_out(b)})", file=sys.stderr)
    print(f"\nwrote {args.out / 'scores.json'} and {args.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
