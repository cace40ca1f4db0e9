"""Closed-loop tuning objectives for the PSO (SPEC 4.3, 4.4; paper section 3.3, Eq. 25).

Tuning cases (project decision, docs/tuning/README.md): per axis the objective is the sum over
three cases, each normalised on its own (:class:`CaseSumObjective`, ``TUNING_CASES``):

- the SPEC 4.3 step test (``step_slew`` 0.1 rad / ``step_pitch`` 20 mm): what SPEC and the paper
  prescribe; it exercises the large-signal, valve-saturated transient;
- the small-signal precision case (``tune_slew`` / ``tune_pitch``): a quintic move well inside the
  valve's speed limit and a load step during the hold, 3 s. Tuned on the step tests alone, PSO
  dropped Q (errors at the 1e-6 rad level are invisible next to the rate-limited transient) and
  the slew set came out much worse than the untuned ltv_mpc on paper_slew (figures in
  docs/tuning/README.md, "Decision");
- the same precision case on bolt_pattern's field plant (``tune_slew_field`` /
  ``tune_pitch_field``: off nominal, sensor resolution and noise on): tuned on the nominal,
  noise-free cases alone, PSO pushed Q/R to the top of the box, and that set falls into a
  rate-saturated limit cycle (slew 0.8 mrad, pitch 0.2 mm) as soon as the position sensor is
  noisy. The case keeps the tuned set robust where it will run.

``--scenario`` (repeatable) replaces the cases. Improved objective of one axis on one case::

    J_case = w1 * ITAE / ITAE_0  +  w2 * U2 / U2_0  +  w3 * E_T / E_T0,    J = sum over the cases
    ITAE = int_0^T t |e| dt,   U2 = int_0^T u^2 dt (u in A),   E_T = |y(T) - y_ref(T)|

with ``e = r - y`` (true position), the integrals by the project's left-rectangle rule
(metrics.py: sample k holds over one control period) and ``(w1, w2, w3)`` from the AHP
(ahp.py: tracking > steady-state accuracy > actuator protection). The subscript 0 is the
value of the *untuned* controller (configuration ``ltv_mpc``) on the same case, so
``J_case = 1`` for it (``J`` = the number of cases) and each weight means what it says.
``E_T`` and ``E_T0`` are both floored at the sensor resolution of the axis (2 pi / 2^20 rad on
the slew gear shaft, 1 um on the cylinder, SPEC 2.6): a final error below what a field
sensor resolves counts as zero error.
Without the floor the tuner chases final errors no field sensor can see (what the first runs
did: docs/tuning/README.md, "Decision").

Baseline objective (SPEC 4.4, PID and ADRC): ``J_case = ITAE / ITAE_0`` with ``ITAE_0`` the
value of the baseline with the paper's gains on that case, summed over the same cases
(normalisation only; the minimiser is the minimiser of the normalised ITAE sum).

Robustness: a particle whose run raises a numerical error, produces NaN/inf, or whose error
exceeds ``divergence_factor`` times the step height gets the finite ``penalty`` (never a
crash); programming errors (TypeError, KeyError, ...) are not swallowed.

Early stop (pso.evaluate_one): all terms are non-negative and the integrals grow with time,
so once the finished cases' costs plus ``w1 ITAE_k/ITAE_0 + w2 U2_k/U2_0`` of the running case
exceed the particle's personal best the run is stopped and that partial sum returned; the swarm
moves exactly as with the full value.

The loop is :class:`drillarm_sim.closed_loop.ClosedLoop`, the simulator's own, recording only what
the objective uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from drillarm_bringup.metrics import compute_metrics, hold_intervals
from drillarm_control.configs import (
    CONFIG_DIR,
    INHERITS,
    ControllerConfig,
    flatten_axis,
    list_configs,
    load_config,
    make_controller,
)

from .ahp import objective_weights
from .closed_loop import ClosedLoop
from .pso import DEFAULT_PENALTY, Param, ParamSpace

#: SPEC 4.3 step test and validation case of each axis (SPEC 4.3, 5).
TUNING_SCENARIO: dict[str, str] = {"slew": "step_slew", "pitch": "step_pitch"}
#: Default PSO tuning cases per axis: the step test, the small-signal precision case and that case
#: on the field plant with real sensors (module doc).
TUNING_CASES: dict[str, tuple[str, ...]] = {"slew": ("step_slew", "tune_slew", "tune_slew_field"),
                                            "pitch": ("step_pitch", "tune_pitch", "tune_pitch_field")}
VALIDATION_SCENARIO: dict[str, str] = {"slew": "paper_slew", "pitch": "paper_pitch"}

#: Floor of the final-error normaliser: sensor resolution per axis (SPEC 2.6), rad or m.
FINAL_ERROR_FLOOR: dict[str, float] = {"slew": 2.0 * math.pi / 2**20, "pitch": 1e-6}

#: The untuned controller the improved objective is normalised by (SPEC 4.3).
UNTUNED_CONFIG = "ltv_mpc"

#: Configuration kinds the tuner handles, with the section its parameters go to.
TUNED_SECTION: dict[str, str] = {"eso_mpc": "mpc", "pid": "pid", "adrc": "adrc"}

# Numerical failures of a candidate controller (a bad particle), as opposed to bugs.
_NUMERICAL_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError, RuntimeError)


# --------------------------------------------------------------------------------------------
# Parameter spaces (SPEC 4.3, 4.4)
# --------------------------------------------------------------------------------------------
#: ESO bandwidth range when w0 is tuned too (rad/s, log scale): from well below the paper's 30
#: to about the slew hydraulic mode (274 rad/s), above which the observer only feeds noise.
W0_RANGE = (10.0, 300.0)


def mpc_space(tune_w0: bool = False, w0_range: tuple[float, float] = W0_RANGE,
              overrides: dict[str, tuple[float, float]] | None = None) -> ParamSpace:
    """(Np, Nc, Q, R, S[, w0]) of SPEC 4.3: Np 5..20, Nc 2..min(15, Np) (integers, Nc <= Np by
    construction), Q 2e10..2e15 and R 5e3..5e5 (log10), S 500..1500 (linear), w0 (log10).

    ``overrides`` replaces ranges by name, e.g. ``{"Q": (2e10, 2e17)}`` for the pitch axis in m.
    """
    rng: dict[str, tuple[float, float]] = {"Np": (5, 20), "Nc": (2, 15), "Q": (2e10, 2e15), "R": (5e3, 5e5),
                                           "S": (500.0, 1500.0), "w0": tuple(w0_range)}
    _apply_overrides(rng, overrides)
    params = [Param("Np", *rng["Np"], "int"), Param("Nc", *rng["Nc"], "int", upper="Np"),
              Param("Q", *rng["Q"], "log"), Param("R", *rng["R"], "log"), Param("S", *rng["S"], "float")]
    if tune_w0:
        params.append(Param("w0", *rng["w0"], "log"))
    return ParamSpace(params)


#: PID ranges (u in mA, e in rad or m, log10): wide enough for both axes' units.
PID_RANGES: dict[str, tuple[float, float]] = {"Kp": (1.0, 1e6), "Ki": (1e-2, 1e6), "Kd": (1e-3, 1e4)}

#: ADRC ranges (log10), the paper's free parameters: LSEF gains k1..k3 (u in mA per b0-scaled
#: error), ESO input gain b0 (per mA), ESO bandwidth w (rad/s), tracking-differentiator speed r0
#: (max reference acceleration, rad/s^2 or m/s^2). r0 <= 1e3: already ~40x what the axes can
#: accelerate (slew full speed 0.23 rad/s within ~10 ms), above it the TD is transparent.
#: Tried and rejected: the bandwidth parameterisation k = (wc^3, 3 wc^2, 3 wc) (nominally stable by
#: construction): ITAE drove wc to its upper bound and the loop chattered at the current limit over
#: the 40 s scenarios (RMS 18-19 mA); the free gains find a position-gain-dominated law
#: (k1 >> k2, k3: the valve-controlled axis is close to an integrator from current to position)
#: that does not chatter, although it violates the nominal Routh condition k3 k2 > k1.
ADRC_RANGES: dict[str, tuple[float, float]] = {"k1": (1.0, 1e7), "k2": (1e-1, 1e5), "k3": (1e-2, 1e3),
                                               "b0": (1.0, 1e5), "w": (5.0, 300.0), "r0": (1e-1, 1e3)}


def pid_space(overrides: dict[str, tuple[float, float]] | None = None) -> ParamSpace:
    rng = dict(PID_RANGES)
    _apply_overrides(rng, overrides)
    return ParamSpace([Param(n, *rng[n], "log") for n in PID_RANGES])


def adrc_space(overrides: dict[str, tuple[float, float]] | None = None) -> ParamSpace:
    rng = dict(ADRC_RANGES)
    _apply_overrides(rng, overrides)
    return ParamSpace([Param(n, *rng[n], "log") for n in ADRC_RANGES])


def _apply_overrides(rng: dict[str, tuple[float, float]], overrides) -> None:
    for name, lohi in (overrides or {}).items():
        if name not in rng:
            raise ValueError(f"range override for unknown parameter {name!r}; known: {sorted(rng)}")
        lo, hi = (float(v) for v in lohi)
        if not lo <= hi:
            raise ValueError(f"range override {name}: need lo <= hi, got {lo}:{hi}")
        rng[name] = (lo, hi)


def space_for(kind: str, tune_w0: bool = False, overrides=None) -> ParamSpace:
    """The search space of a configuration kind (eso_mpc, pid, adrc)."""
    if kind == "eso_mpc":
        return mpc_space(tune_w0=tune_w0, overrides=overrides)
    if tune_w0:
        raise ValueError("--tune-w0 applies to the eso_mpc kind only (ADRC tunes its w anyway)")
    if kind == "pid":
        return pid_space(overrides)
    if kind == "adrc":
        return adrc_space(overrides)
    raise ValueError(f"no search space for configuration kind {kind!r}")


# --------------------------------------------------------------------------------------------
# Configurations with particle values
# --------------------------------------------------------------------------------------------
def with_params(config: ControllerConfig, axis: str, params: dict[str, Any], name: str | None = None,
                description: str | None = None) -> ControllerConfig:
    """A copy of ``config`` with the particle's values in the tuned section of ``axis``
    (``w0`` goes to the ESO section); validated like a loaded file."""
    ac = config.axis(axis)
    section = TUNED_SECTION[config.kind]
    secs = dict(ac.sections)
    own = {k: v for k, v in params.items() if k != "w0"}
    secs[section] = replace(secs[section], **own)
    if "w0" in params:
        secs["eso"] = replace(secs["eso"], w0=float(params["w0"]))
    axes = dict(config.axes)
    axes[axis] = replace(ac, sections=secs)
    out = replace(config, axes=axes, name=name or config.name,
                  description=config.description if description is None else description)
    # round trip through the validating parser: a particle can never produce an invalid file
    return parse_roundtrip(out)


def config_to_data(config: ControllerConfig, inherits: str | None = None,
                   only: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ROS 2 parameter-file mapping of a configuration (layout of config/*.yaml).

    inherits + only: an inheriting file (``inherits: <base>``) that holds, per axis in ``only``,
    just the named tuned parameters (``w0`` in the eso section, the rest in the kind's tuned
    section, e.g. mpc); axes not in ``only`` are left to the base.
    """
    body: dict[str, Any] = {"config_name": config.name}
    if inherits:
        body[INHERITS] = str(inherits)
    body["kind"] = config.kind
    if config.description:
        body["description"] = config.description
    for axis in ("slew", "pitch"):
        if axis not in config.axes or (only is not None and axis not in only):
            continue
        nested: dict[str, dict[str, Any]] = {}
        if only is not None:
            ac = config.axis(axis)
            for k in only[axis]:
                sec = "eso" if k == "w0" else TUNED_SECTION[config.kind]
                nested.setdefault(sec, {})[k] = _plain(getattr(ac.get(sec), k))
        else:
            for key, value in flatten_axis(config, axis).items():
                _, sec, k = key.split(".")
                nested.setdefault(sec, {})[k] = _plain(value)
        body[axis] = nested
    return {"/**": {"ros__parameters": body}}


def _plain(v: Any) -> Any:
    if isinstance(v, bool | str):
        return v
    if isinstance(v, int | np.integer):
        return int(v)
    return float(v)


def parse_roundtrip(config: ControllerConfig) -> ControllerConfig:
    from drillarm_control.configs import parse_config

    return parse_config(config_to_data(config), config.name)


def write_config_yaml(config: ControllerConfig, path: str | Path, header: str = "",
                      inherits: str | None = None, only: dict[str, Any] | None = None) -> Path:
    """Write ``config`` as a parameter file that controller_node and load_config read as is
    (``inherits``/``only``: see :func:`config_to_data`). ValueError if it does not load back to
    ``config``'s values (e.g. an inheriting file whose base does not give the rest)."""
    from .pso import atomic_write_text

    text = yaml.safe_dump(config_to_data(config, inherits, only), sort_keys=False, default_flow_style=None,
                          width=120)
    lines = "".join(f"# {ln}\n" if ln else "#\n" for ln in header.rstrip("\n").split("\n")) if header else ""
    atomic_write_text(path, lines + text)
    back = load_config(path)  # must load back, to the same values
    if any(flatten_axis(back, a) != flatten_axis(config, a) for a in config.axes):
        raise ValueError(f"{path}: the written file does not load back to the tuned values "
                         f"(base {inherits!r} differs from the configuration the values were tuned in)")
    return Path(path)


def default_untuned_config() -> str:
    """``ltv_mpc`` (SPEC 4.3's untuned controller); ValueError if it is not shipped."""
    if UNTUNED_CONFIG not in list_configs():
        raise ValueError(f"the untuned configuration {UNTUNED_CONFIG!r} is not in {CONFIG_DIR}; "
                         f"pass --norm-config with one of {list_configs()}")
    return UNTUNED_CONFIG


# --------------------------------------------------------------------------------------------
# The closed loop and the objective
# --------------------------------------------------------------------------------------------
@dataclass
class LoopOutcome:
    """One closed-loop run of one axis: samples up to where it stopped."""

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    complete: bool
    """Ran to the scenario's end."""
    reason: str = ""
    """Why it stopped early: 'bound' (running cost above the bound), 'diverged', 'error: ...'."""
    partial_cost: float = math.nan


def _step_height(scenario, axis: str) -> float:
    sc = scenario.axes[axis]
    targets = list(sc.targets) + [sc.initial]
    return max(abs(x - sc.initial) for x in targets) or 1.0


def run_axis(axis: str, scenario, config: ControllerConfig, plant_params=None, period_s: float = 0.001,
             max_error: float = math.inf, bound_fn=None, check_every: int = 25) -> LoopOutcome:
    """Closed loop of one axis under ``config`` (the simulate.py contract, lean recording).

    max_error: stop ('diverged') when |r - y| exceeds it or turns non-finite.
    bound_fn(k, t, r, y, u) -> bool: checked every ``check_every`` samples; True stops ('bound').
    """
    from drillarm_plant.plant import Plant
    from drillarm_plant.scenarios import load_scenario

    sc = load_scenario(scenario)
    plant = Plant(plant_params, sc, period_s=period_s)
    ts = plant.period_s
    n = int(round(sc.duration_s / ts))
    ctrl = make_controller(axis, config, plant_params=plant_params, period_s=ts)
    loop = ClosedLoop(plant, {axis: ctrl})
    t = (np.arange(n, dtype=np.int64) * plant.period_ns) * 1e-9
    r, y, u = np.zeros(n), np.zeros(n), np.zeros(n)
    ax = plant.axis(axis)
    why = ""

    def record(k, meas, refs, currents) -> bool:
        nonlocal why
        yk = y[k] = ax.position
        rk = r[k] = float(refs[axis][0])     # Python floats: numpy scalar arithmetic is slower
        uk = u[k] = currents[axis]
        if not (abs(rk - yk) <= max_error and math.isfinite(uk)):
            why = "diverged"
        elif bound_fn is not None and k % check_every == check_every - 1 and bound_fn(k, t, r, y, u):
            why = "bound"
        return bool(why)

    try:
        done = loop.run(n, record)
    except _NUMERICAL_ERRORS as exc:
        k = loop.k
        return LoopOutcome(t[:k + 1], r[:k + 1], y[:k + 1], u[:k + 1], False,
                           f"error: {type(exc).__name__}: {exc}")
    if why:
        return LoopOutcome(t[:done + 1], r[:done + 1], y[:done + 1], u[:done + 1], False, why)
    return LoopOutcome(t, r, y, u, True)


def objective_terms(t, r, y, u, period_s: float) -> dict[str, float]:
    """Raw terms of the improved objective: ITAE (rad s^2 or m s^2), U2 = int u^2 dt (A^2 s),
    E_T = |y(T) - y_ref(T)| (rad or m); plus the SPEC 6 metrics."""
    met = compute_metrics(t, r, y, u, period_s=period_s)
    u = np.asarray(u, dtype=float)
    u2 = float(np.sum(u * u * hold_intervals(np.asarray(t, dtype=float), period_s)))
    return {"ITAE": met["ITAE"], "U2": u2, "E_T": met["final_abs_error"], "metrics": met}


@dataclass(frozen=True)
class ClosedLoopObjective:
    """Picklable PSO objective: the cost of a particle on one tuning case of one axis.

    kind "improved": J = sum_i w_i term_i / norm_i over (ITAE, U2, E_T);
    kind "itae": J = ITAE / norm_0 (weights and other norms unused).
    base: the configuration the particle's values are put into (kind eso_mpc / pid / adrc).
    """

    kind: str
    axis: str
    base: ControllerConfig
    scenario: str
    weights: tuple[float, float, float] = (1.0, 0.0, 0.0)
    norms: tuple[float, float, float] = (1.0, 1.0, 1.0)
    penalty: float = DEFAULT_PENALTY
    divergence_factor: float = 5.0
    period_s: float = 0.001
    final_floor: float = 0.0
    """E_T below this counts as this (sensor resolution, rad or m); 0 = no floor."""
    supports_bound: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        if self.kind not in ("improved", "itae"):
            raise ValueError(f"objective kind must be 'improved' or 'itae', got {self.kind!r}")
        if not all(n > 0 and math.isfinite(n) for n in self.norms):
            raise ValueError(f"objective norms must be finite and > 0, got {self.norms}")

    def _weights(self) -> tuple[float, float, float]:
        return self.weights if self.kind == "improved" else (1.0, 0.0, 0.0)

    def cost_of_terms(self, terms: dict[str, float]) -> float:
        w = self._weights()
        return (w[0] * terms["ITAE"] / self.norms[0] + w[1] * terms["U2"] / self.norms[1]
                + w[2] * max(terms["E_T"], self.final_floor) / self.norms[2])

    def config_for(self, params: dict[str, Any]) -> ControllerConfig:
        return with_params(self.base, self.axis, params)

    def evaluate(self, params: dict[str, Any], bound: float | None = None) -> dict[str, Any]:
        """Cost and terms of one particle: {'cost', 'complete', 'reason', 'terms' (if complete)}."""
        from drillarm_plant.scenarios import load_scenario

        cfg = self.config_for(params)  # outside the try: an invalid value here is a bug, not a particle
        sc = load_scenario(self.scenario)
        w = self._weights()
        ts = self.period_s
        limit = None if bound is None else bound * (1.0 + 1e-9)  # never stop on a rounding tie
        acc = {"k": 0, "itae": 0.0, "u2": 0.0}

        def over_bound(k, t, r, y, u) -> bool:
            k0 = acc["k"]
            seg = slice(k0, k + 1)
            acc["itae"] += float(np.sum(t[seg] * np.abs(r[seg] - y[seg]))) * ts
            acc["u2"] += float(np.sum(u[seg] * u[seg])) * ts
            acc["k"] = k + 1
            partial = w[0] * acc["itae"] / self.norms[0] + w[1] * acc["u2"] / self.norms[1]
            acc["partial"] = partial
            return partial > limit

        out = run_axis(self.axis, sc, cfg, period_s=ts,
                       max_error=self.divergence_factor * _step_height(sc, self.axis),
                       bound_fn=over_bound if limit is not None else None)
        if out.complete:
            try:
                terms = objective_terms(out.t, out.r, out.y, out.u, ts)
            except ValueError as exc:  # non-finite samples
                return {"cost": self.penalty, "complete": False, "reason": f"error: {exc}"}
            cost = self.cost_of_terms(terms)
            if not math.isfinite(cost):
                return {"cost": self.penalty, "complete": False, "reason": "non-finite cost"}
            return {"cost": cost, "complete": True, "reason": "", "terms": terms}
        if out.reason == "bound":
            return {"cost": float(acc["partial"]), "complete": False, "reason": "bound"}
        return {"cost": self.penalty, "complete": False, "reason": out.reason}

    def __call__(self, params: dict[str, Any], bound: float | None = None) -> float:
        return float(self.evaluate(params, bound)["cost"])

    def describe(self) -> dict[str, Any]:
        """JSON-able identity (goes into the PSO checkpoint fingerprint)."""
        return {"kind": self.kind, "axis": self.axis, "scenario": self.scenario,
                "base": config_to_data(self.base), "weights": list(self.weights), "norms": list(self.norms),
                "penalty": self.penalty, "divergence_factor": self.divergence_factor,
                "period_s": self.period_s, "final_floor": self.final_floor}


def evaluation_order(scenarios) -> tuple[int, ...]:
    """Order in which :class:`CaseSumObjective` runs its cases (it matters only under a bound).

    Off-nominal cases first (a scenario with ``plant`` or ``sensors`` overrides, the field
    cases), then the others as listed. Why: on the field case a poor particle fails (a
    sensor-noise limit cycle, a slow settle) and its running cost passes its personal best
    early, while every particle scores about the same on the valve-saturated step test. What it
    saves on the shipped swarms is measured in docs/tuning/README.md ("Runs").
    """
    from drillarm_plant.scenarios import load_scenario

    names = list(scenarios)
    off_nominal = [i for i, n in enumerate(names) if (sc := load_scenario(n)).plant or sc.sensors]
    return tuple(off_nominal + [i for i in range(len(names)) if i not in off_nominal])


@dataclass(frozen=True)
class CaseSumObjective:
    """Picklable PSO objective: the sum of :class:`ClosedLoopObjective` costs over tuning cases.

    All cases share the axis, base, kind and weights; each has its own normalisers. A particle
    penalised in any case gets the penalty (not a sum). Early stop: the bound is spent case by
    case (finished costs + the running case's partial sum, a lower bound of the total).

    Evaluation order (``order``, indices into ``cases``; default :func:`evaluation_order`):
    only with a bound does it matter, and only for the time spent: a complete evaluation's
    cost is summed in the listed order whatever the order of the runs, so costs, the swarm
    and the result are the same for every order (tested); a particle stopped at the bound
    records a different lower bound (all above its personal best).
    """

    cases: tuple[ClosedLoopObjective, ...]
    order: tuple[int, ...] | None = None
    supports_bound: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        if not self.cases:
            raise ValueError("CaseSumObjective needs at least one case")
        def shared(c: ClosedLoopObjective) -> tuple:
            return c.axis, c.kind, c.base, c.weights, c.penalty

        for c in self.cases[1:]:
            if shared(c) != shared(self.cases[0]):
                raise ValueError("all tuning cases must share axis, kind, base, weights and penalty")
        if self.order is None:
            object.__setattr__(self, "order", evaluation_order(self.scenarios))
        elif sorted(self.order) != list(range(len(self.cases))):
            raise ValueError(f"order must be a permutation of 0..{len(self.cases) - 1}, got {self.order}")

    @property
    def axis(self) -> str:
        return self.cases[0].axis

    @property
    def kind(self) -> str:
        return self.cases[0].kind

    @property
    def base(self) -> ControllerConfig:
        return self.cases[0].base

    @property
    def scenarios(self) -> tuple[str, ...]:
        return tuple(c.scenario for c in self.cases)

    @property
    def penalty(self) -> float:
        return self.cases[0].penalty

    def config_for(self, params: dict[str, Any]) -> ControllerConfig:
        return self.cases[0].config_for(params)

    def with_base(self, base: ControllerConfig) -> CaseSumObjective:
        """The same objective (cases, norms, order) with another base configuration."""
        return CaseSumObjective(tuple(replace(c, base=base) for c in self.cases), self.order)

    def evaluate(self, params: dict[str, Any], bound: float | None = None) -> dict[str, Any]:
        """{'cost', 'complete', 'reason', 'cases': [per-case evaluate() with 'scenario']}.

        ``cases`` holds the cases that ran (all of them when complete), in the listed order;
        the cases run in ``order``, and a complete cost is the sum in the listed order."""
        total = 0.0
        done: dict[int, dict[str, Any]] = {}

        def out(cost: float, reason: str) -> dict[str, Any]:
            return {"cost": cost, "complete": not reason, "reason": reason,
                    "cases": [done[i] for i in sorted(done)]}

        for i in self.order:
            c = self.cases[i]
            rest = None if bound is None else bound - total
            if rest is not None and rest < 0.0:  # already above the bound: the rest only adds
                return out(total, "bound")
            ev = c.evaluate(params, rest)
            done[i] = {"scenario": c.scenario, **ev}
            if ev["reason"] not in ("", "bound"):
                return out(c.penalty, ev["reason"])
            total += float(ev["cost"])
            if ev["reason"] == "bound":
                return out(total, "bound")
        total = 0.0
        for i in range(len(self.cases)):  # the listed order: the same float sum for every order
            total += float(done[i]["cost"])
        return out(total, "")

    def __call__(self, params: dict[str, Any], bound: float | None = None) -> float:
        return float(self.evaluate(params, bound)["cost"])

    def describe(self) -> dict[str, Any]:
        """JSON-able identity (goes into the PSO checkpoint fingerprint)."""
        return {"kind": "sum", "cases": [c.describe() for c in self.cases]}


def reference_terms(axis: str, config: ControllerConfig | str, scenario: str | None = None,
                    period_s: float = 0.001) -> dict[str, float]:
    """Objective terms of a configuration as it is (the normaliser); ValueError if its run fails."""
    from drillarm_plant.scenarios import load_scenario

    cfg = load_config(config)
    sc = load_scenario(scenario or TUNING_SCENARIO[axis])
    out = run_axis(axis, sc, cfg, period_s=period_s)
    if not out.complete:
        raise ValueError(f"reference run of {cfg.name!r} on {sc.name} ({axis}) failed: {out.reason}")
    return objective_terms(out.t, out.r, out.y, out.u, period_s)


def _case_list(axis: str, scenarios) -> tuple[str, ...]:
    if scenarios is None:
        return TUNING_CASES[axis]
    if isinstance(scenarios, str | Path):
        return (str(scenarios),)
    out = tuple(str(s) for s in scenarios)
    if not out:
        raise ValueError("at least one tuning scenario is needed")
    return out


def make_case_objective(axis: str, base_cfg: ControllerConfig, scenario: str, norm_cfg: ControllerConfig,
                        period_s: float = 0.001,
                        penalty: float = DEFAULT_PENALTY) -> tuple[ClosedLoopObjective, dict[str, Any]]:
    """The objective of one case, normalised by ``norm_cfg`` on that case; (objective, info)."""
    from drillarm_plant.scenarios import load_scenario

    if axis not in load_scenario(scenario).axes:
        raise ValueError(f"tuning scenario {scenario!r} has no {axis!r} axis")
    terms = reference_terms(axis, norm_cfg, scenario, period_s)
    if base_cfg.kind == "eso_mpc":
        ahp = objective_weights()
        norms = (terms["ITAE"], terms["U2"], max(terms["E_T"], FINAL_ERROR_FLOOR[axis]))
        obj = ClosedLoopObjective("improved", axis, base_cfg, scenario, weights=tuple(ahp.weights),
                                  norms=norms, penalty=penalty, period_s=period_s,
                                  final_floor=FINAL_ERROR_FLOOR[axis])
    else:
        obj = ClosedLoopObjective("itae", axis, base_cfg, scenario, norms=(terms["ITAE"], 1.0, 1.0),
                                  penalty=penalty, period_s=period_s)
    info = {"scenario": scenario, "norm_terms": {k: v for k, v in terms.items() if k != "metrics"},
            "norms": list(obj.norms)}
    return obj, info


def make_objective(axis: str, base: ControllerConfig | str, norm_config: ControllerConfig | str | None = None,
                   scenarios=None, period_s: float = 0.001,
                   penalty: float = DEFAULT_PENALTY) -> tuple[CaseSumObjective, dict[str, Any]]:
    """The objective for tuning ``base`` on ``axis``: the sum over the tuning cases, each
    normalised on its own case.

    scenarios: a scenario name/path or a sequence of them; default ``TUNING_CASES[axis]`` (the
    step test, the precision case and the field case). eso_mpc: the improved objective with AHP weights,
    normalised by ``norm_config`` (default ``ltv_mpc``, the untuned controller). pid / adrc:
    ITAE, normalised by ``base`` as given (the paper's gains) unless ``norm_config`` says
    otherwise. Returns (objective, info) where info has the normaliser's name, per-case terms
    (``cases``) and the AHP result.
    """
    base_cfg = load_config(base)
    base_cfg.axis(axis)
    cases = _case_list(axis, scenarios)
    info: dict[str, Any] = {"scenario": " + ".join(cases), "scenarios": list(cases), "base": base_cfg.name}
    if base_cfg.kind == "eso_mpc":
        ahp = objective_weights()
        norm_cfg = load_config(norm_config if norm_config is not None else default_untuned_config())
        info["objective"] = "improved"
        info["ahp"] = {"weights": list(ahp.weights), "criteria": list(ahp.criteria),
                       "lambda_max": ahp.lambda_max, "ci": ahp.ci, "cr": ahp.cr}
    else:
        norm_cfg = load_config(norm_config) if norm_config is not None else base_cfg
        info["objective"] = "itae"
    objs, case_info = [], []
    for sc in cases:
        o, ci = make_case_objective(axis, base_cfg, sc, norm_cfg, period_s, penalty)
        objs.append(o)
        case_info.append(ci)
    info["norm_config"] = norm_cfg.name
    info["cases"] = case_info
    return CaseSumObjective(tuple(objs)), info
