"""Particle swarm optimisation engine for offline controller tuning (SPEC 4.3, paper section 3.3).

Standard global-best PSO with a linearly decreasing inertia weight (Shi & Eberhart 1998),
written with numpy so that it is seeded, batch-evaluated and checkpointable:

    v <- w_k v + c1 r1 (p_best - x) + c2 r2 (g_best - x),   r1, r2 ~ U(0, 1) per coordinate
    v <- clip(v, -v_max, v_max)
    x <- x + v;  a coordinate that leaves [0, 1] is put on the wall and its velocity zeroed
    w_k = w_start + (w_end - w_start) (k - 1) / (K - 2),  k = 1 .. K-1 (update index)

Every particle lives in the unit hypercube; `ParamSpace` decodes a unit coordinate into the
controller's parameter (linear, log10 or integer with equal-probability bins, optionally with
an upper bound given by another integer parameter, which keeps e.g. ``Nc <= Np`` true for
every particle ever evaluated by construction, no repair needed).

One *iteration* evaluates the whole swarm once (iteration 1 = the initial swarm), so a run
of ``swarm_size x iterations`` costs exactly that many objective evaluations (paper: 100 x 100).

Determinism: all random numbers come from one ``numpy.random.Generator`` (PCG64, seeded),
drawn in a fixed order in the main process; the swarm is evaluated as a batch by a backend
that returns the costs ordered by particle index (never by completion order); ties are
broken by the lowest particle index. So the same seed gives the same result with the serial,
process-pool and Dask backends and any worker count. After every iteration the full state
(RNG state, swarm, velocities, personal and global bests, history) is written atomically to a
JSON checkpoint; ``resume=True`` continues from it to exactly the result of an uninterrupted run.

Why not pyswarms: unmaintained since 2021, draws from the global ``np.random`` state (not
reproducible in a library), evaluates through its own multiprocessing pool only, has no
checkpoint/resume with the RNG state and no integer or dependent-bound parameters; the
algorithm itself is twenty lines of numpy.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

#: Cost given to a particle whose evaluation returned NaN/inf (finite, far above any normalised cost).
DEFAULT_PENALTY = 1.0e6

CHECKPOINT_FORMAT = "drillarm-pso-checkpoint"
CHECKPOINT_VERSION = 1

Objective = Callable[[dict[str, Any]], float]

#: Significant digits of decoded float values: decode(encode(v)) == v for values given with up
#: to 12 digits (e.g. a base configuration seeded as particle 0), and readable YAML numbers.
DECODE_DIGITS = 12


# --------------------------------------------------------------------------------------------
# Parameter space
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    """One search dimension, encoded as a unit coordinate ``x`` in [0, 1].

    kind "float": value = lo + x (hi - lo).
    kind "log":   value = 10 ** (log10 lo + x (log10 hi - log10 lo))  (lo, hi > 0).
                  Float values are rounded to DECODE_DIGITS significant digits.
    kind "int":   value = lo + min(floor(x m), m - 1) with m = hi_eff - lo + 1 bins of equal
                  width; hi_eff = min(hi, value of parameter ``upper``) if ``upper`` is set
                  (that parameter must be an earlier "int"), so ``value <= upper`` always.
    """

    name: str
    lo: float
    hi: float
    kind: str = "float"
    upper: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("float", "log", "int"):
            raise ValueError(f"Param {self.name}: kind must be float, log or int, got {self.kind!r}")
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)) or not self.lo <= self.hi:
            raise ValueError(f"Param {self.name}: need finite lo <= hi, got [{self.lo}, {self.hi}]")
        if self.kind == "log" and self.lo <= 0.0:
            raise ValueError(f"Param {self.name}: log range needs lo > 0, got {self.lo}")
        if self.kind == "int" and (self.lo != int(self.lo) or self.hi != int(self.hi)):
            raise ValueError(f"Param {self.name}: int range needs integer bounds, got [{self.lo}, {self.hi}]")
        if self.upper is not None and self.kind != "int":
            raise ValueError(f"Param {self.name}: 'upper' is only supported for int parameters")


def _round_sig(v: float, digits: int = DECODE_DIGITS) -> float:
    return float(f"{v:.{digits}g}")


class ParamSpace:
    """An ordered set of `Param`s with decode (unit cube -> values) and encode (values -> unit cube)."""

    def __init__(self, params: Sequence[Param]):
        params = tuple(params)
        if not params:
            raise ValueError("ParamSpace: at least one parameter is needed")
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise ValueError(f"ParamSpace: duplicate parameter names in {names}")
        for i, p in enumerate(params):
            if p.upper is not None:
                j = names.index(p.upper) if p.upper in names else -1
                if j < 0 or j >= i or params[j].kind != "int":
                    raise ValueError(f"Param {p.name}: upper={p.upper!r} must name an earlier int parameter")
                if params[j].lo < p.lo:
                    raise ValueError(f"Param {p.name}: upper {p.upper} can go below its lower bound {p.lo}")
        self.params = params
        self.names = tuple(names)

    @property
    def dim(self) -> int:
        return len(self.params)

    def _int_hi(self, p: Param, values: dict[str, Any]) -> int:
        hi = int(p.hi)
        if p.upper is not None:
            hi = min(hi, int(values[p.upper]))
        return hi

    def decode(self, x) -> dict[str, Any]:
        """Parameter values (int for "int" parameters, float otherwise) of one unit coordinate vector."""
        x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
        if x.shape != (self.dim,):
            raise ValueError(f"ParamSpace.decode: expected shape ({self.dim},), got {x.shape}")
        out: dict[str, Any] = {}
        for xi, p in zip(x, self.params, strict=True):
            xi = float(xi)
            if p.kind == "float":
                out[p.name] = _round_sig(min(max(p.lo + xi * (p.hi - p.lo), p.lo), p.hi))
            elif p.kind == "log":
                a, b = math.log10(p.lo), math.log10(p.hi)
                out[p.name] = _round_sig(min(max(10.0 ** (a + xi * (b - a)), p.lo), p.hi))
            else:
                lo, hi = int(p.lo), self._int_hi(p, out)
                m = hi - lo + 1
                out[p.name] = lo + min(int(math.floor(xi * m)), m - 1)
        return out

    def encode(self, values: dict[str, Any]) -> np.ndarray:
        """Unit coordinates of parameter values (ints at their bin centre); ValueError if out of range."""
        missing = [n for n in self.names if n not in values]
        if missing:
            raise ValueError(f"ParamSpace.encode: missing values for {missing}")
        x = np.empty(self.dim)
        for i, p in enumerate(self.params):
            v = float(values[p.name])
            if p.kind == "int":
                lo, hi = int(p.lo), self._int_hi(p, values)
                if v != int(v) or not lo <= v <= hi:
                    raise ValueError(f"ParamSpace.encode: {p.name}={values[p.name]} is not an integer "
                                     f"in [{lo}, {hi}]")
                x[i] = (v - lo + 0.5) / (hi - lo + 1)
            else:
                if not p.lo <= v <= p.hi:
                    raise ValueError(f"ParamSpace.encode: {p.name}={v} outside [{p.lo}, {p.hi}]")
                if p.hi == p.lo:
                    x[i] = 0.5
                elif p.kind == "float":
                    x[i] = (v - p.lo) / (p.hi - p.lo)
                else:
                    a, b = math.log10(p.lo), math.log10(p.hi)
                    x[i] = (math.log10(v) - a) / (b - a)
        return x

    def describe(self) -> list[dict[str, Any]]:
        return [asdict(p) for p in self.params]


# --------------------------------------------------------------------------------------------
# Options, state, result
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PSOOptions:
    """PSO settings (defaults: the paper's budget, Shi-Eberhart inertia schedule).

    swarm_size: particles per iteration (paper: 100).
    iterations: swarm evaluations in total, including the initial swarm (paper: 100).
    w_start, w_end: inertia weight, linearly decreasing over the updates (dimensionless).
    c1, c2: cognitive and social acceleration coefficients.
    v_max: velocity clamp per coordinate, in unit-cube lengths (0.2 = a fifth of each range);
        initial velocities are U(-v_max, v_max).
    penalty: cost that replaces a NaN/inf evaluation (finite).
    """

    swarm_size: int = 100
    iterations: int = 100
    w_start: float = 0.9
    w_end: float = 0.4
    c1: float = 2.0
    c2: float = 2.0
    v_max: float = 0.2
    penalty: float = DEFAULT_PENALTY

    def __post_init__(self) -> None:
        if self.swarm_size < 1 or self.iterations < 1:
            raise ValueError(f"PSOOptions: swarm_size and iterations must be >= 1, got "
                             f"{self.swarm_size}, {self.iterations}")
        if not 0.0 < self.v_max <= 1.0:
            raise ValueError(f"PSOOptions: v_max must be in (0, 1], got {self.v_max}")
        if not math.isfinite(self.penalty):
            raise ValueError("PSOOptions: penalty must be finite")

    def inertia(self, k: int) -> float:
        """Inertia weight of update ``k`` (1 .. iterations-1)."""
        if self.iterations <= 2:
            return self.w_start
        return self.w_start + (self.w_end - self.w_start) * (k - 1) / (self.iterations - 2)


@dataclass
class PSOResult:
    """Outcome of a (possibly partial) PSO run.

    best_params / best_cost / best_x: global best (decoded values, cost, unit coordinates).
    iterations_done: swarm evaluations done so far; complete: iterations_done == options.iterations.
    history: one dict per iteration (iteration, best_cost, iter_min, iter_mean, inertia,
        best_params, n_penalised, wall_s).
    evaluated_x / evaluated_costs: every particle ever evaluated (row = iteration-major,
        particle-minor), unit coordinates and cost; `evaluated_params()` decodes them.
    """

    best_params: dict[str, Any]
    best_cost: float
    best_x: np.ndarray
    iterations_done: int
    complete: bool
    seed: int
    options: PSOOptions
    space: ParamSpace
    history: list[dict[str, Any]]
    evaluated_x: np.ndarray
    evaluated_costs: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def evaluated_params(self) -> list[dict[str, Any]]:
        return [self.space.decode(x) for x in self.evaluated_x]

    def best_costs(self) -> np.ndarray:
        return np.array([h["best_cost"] for h in self.history])

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "best_params": self.best_params,
            "best_cost": self.best_cost,
            "best_x": self.best_x.tolist(),
            "iterations_done": self.iterations_done,
            "complete": self.complete,
            "seed": self.seed,
            "options": asdict(self.options),
            "space": self.space.describe(),
            "history": self.history,
            "evaluations": {
                "names": list(self.space.names),
                "params": [[p[n] for n in self.space.names] for p in self.evaluated_params()],
                "costs": self.evaluated_costs.tolist(),
            },
            "meta": self.meta,
        }


# --------------------------------------------------------------------------------------------
# Evaluation backends (all return costs in particle order)
# --------------------------------------------------------------------------------------------
def evaluate_one(objective: Objective, params: dict[str, Any], bound: float | None = None) -> float:
    """Call the objective on one particle (module-level so that it pickles to workers).

    ``bound`` (the particle's personal best so far) is passed on only to objectives that declare
    ``supports_bound = True``: such an objective may stop early once its running cost (a sum of
    non-negative terms) exceeds the bound and return that partial sum, a lower bound above
    ``bound``. The swarm then moves exactly as with the full value, since only costs below the
    personal best change anything (see run_pso).
    """
    if bound is not None and getattr(objective, "supports_bound", False):
        return float(objective(params, bound=bound))
    return float(objective(params))


class Backend(Protocol):
    def map(self, objective: Objective, params: list[dict[str, Any]],
            bounds: list[float | None] | None = None) -> list[float]: ...

    def close(self) -> None: ...


class SerialBackend:
    """Evaluate in this process, one particle after the other."""

    name = "serial"
    workers = 1

    def map(self, objective: Objective, params: list[dict[str, Any]],
            bounds: list[float | None] | None = None) -> list[float]:
        bounds = bounds or [None] * len(params)
        return [evaluate_one(objective, p, b) for p, b in zip(params, bounds, strict=True)]

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def default_workers() -> int:
    """Usable cores of this process (affinity-aware)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


# Each closed-loop simulation is single-threaded; BLAS threads would only oversubscribe the cores.
_SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                      "NUMBA_NUM_THREADS": "1"}


class ProcessBackend:
    """Local worker processes (ProcessPoolExecutor, 'forkserver' start method: no fork of a
    threaded parent). ``executor.map`` returns results in submission order."""

    name = "process"

    def __init__(self, workers: int | None = None, start_method: str = "forkserver"):
        import multiprocessing as mp

        self.workers = default_workers() if workers is None else int(workers)
        if self.workers < 1:
            raise ValueError(f"ProcessBackend: workers must be >= 1, got {workers}")
        for k, v in _SINGLE_THREAD_ENV.items():
            os.environ.setdefault(k, v)  # inherited by the workers
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context(start_method))

    def map(self, objective: Objective, params: list[dict[str, Any]],
            bounds: list[float | None] | None = None) -> list[float]:
        objs = [objective] * len(params)
        bounds = bounds or [None] * len(params)
        return list(self._pool.map(evaluate_one, objs, params, bounds, chunksize=1))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DaskBackend:
    """A Dask distributed cluster: ``DaskBackend(address)`` connects to a running scheduler
    (``tcp://host:8786``), ``DaskBackend(client=c)`` reuses a client. The objective is
    scattered once per batch; ``client.gather`` returns the results in submission order.
    The workers must be able to import drillarm_sim and drillarm_control (same environment)."""

    name = "dask"

    def __init__(self, address: str | None = None, client=None, timeout_s: float = 30.0):
        from distributed import Client

        if (address is None) == (client is None):
            raise ValueError("DaskBackend: give exactly one of address or client")
        self._own = client is None
        self.client = client if client is not None else Client(address, timeout=timeout_s)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))

    def map(self, objective: Objective, params: list[dict[str, Any]],
            bounds: list[float | None] | None = None) -> list[float]:
        obj = self.client.scatter(objective, broadcast=True, hash=False)
        bounds = bounds or [None] * len(params)
        futures = self.client.map(evaluate_one, [obj] * len(params), params, bounds, pure=False)
        try:
            return [float(c) for c in self.client.gather(futures)]
        finally:
            del futures, obj

    def close(self) -> None:
        if self._own:
            self.client.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_backend(workers: int | None = None, scheduler: str | None = None):
    """Backend for the CLI: Dask if a scheduler address is given, serial for 1 worker, else processes."""
    if scheduler:
        return DaskBackend(scheduler)
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return SerialBackend() if n == 1 else ProcessBackend(n)


# --------------------------------------------------------------------------------------------
# Checkpoint
# --------------------------------------------------------------------------------------------
def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader (or a kill) sees either the old or the new file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _fingerprint(space: ParamSpace, options: PSOOptions, seed: int, n_init: int,
                 problem: dict[str, Any] | None, early_stop: bool) -> dict[str, Any]:
    # Everything that changes the trajectory of the swarm; a resume must match it exactly.
    return json.loads(json.dumps({"space": space.describe(), "options": asdict(options), "seed": int(seed),
                                  "initial_points": n_init, "problem": problem or {},
                                  "early_stop": bool(early_stop)}))


@dataclass
class _State:
    iteration: int
    rng: np.random.Generator
    x: np.ndarray
    v: np.ndarray
    pbest_x: np.ndarray
    pbest_f: np.ndarray
    gbest_x: np.ndarray
    gbest_f: float
    history: list[dict[str, Any]]
    evaluated_x: list[list[float]]
    evaluated_costs: list[float]

    def to_json(self, fingerprint: dict[str, Any]) -> str:
        return json.dumps({
            "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
            "fingerprint": fingerprint, "iteration": self.iteration,
            "rng_state": self.rng.bit_generator.state,
            "x": self.x.tolist(), "v": self.v.tolist(),
            "pbest_x": self.pbest_x.tolist(), "pbest_f": self.pbest_f.tolist(),
            "gbest_x": self.gbest_x.tolist(), "gbest_f": self.gbest_f,
            "history": self.history,
            "evaluated_x": self.evaluated_x, "evaluated_costs": self.evaluated_costs,
        })  # json writes floats with repr(): exact round trip

    @classmethod
    def from_json(cls, text: str, fingerprint: dict[str, Any], path: str) -> _State:
        d = json.loads(text)
        if d.get("format") != CHECKPOINT_FORMAT or d.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"{path}: not a drillarm PSO checkpoint (version {CHECKPOINT_VERSION})")
        if d["fingerprint"] != fingerprint:
            diff = sorted(k for k in set(fingerprint) | set(d["fingerprint"])
                          if fingerprint.get(k) != d["fingerprint"].get(k))
            raise ValueError(f"{path}: checkpoint was written for different settings ({', '.join(diff)} "
                             "differ); use the same options, seed and problem, or another checkpoint")
        bg = getattr(np.random, d["rng_state"]["bit_generator"])()
        bg.state = d["rng_state"]
        return cls(iteration=int(d["iteration"]), rng=np.random.Generator(bg), x=np.array(d["x"]),
                   v=np.array(d["v"]), pbest_x=np.array(d["pbest_x"]), pbest_f=np.array(d["pbest_f"]),
                   gbest_x=np.array(d["gbest_x"]), gbest_f=float(d["gbest_f"]), history=d["history"],
                   evaluated_x=d["evaluated_x"], evaluated_costs=d["evaluated_costs"])


# --------------------------------------------------------------------------------------------
# The optimiser
# --------------------------------------------------------------------------------------------
def run_pso(objective: Objective, space: ParamSpace, options: PSOOptions = PSOOptions(), seed: int = 0,
            backend: Backend | None = None, checkpoint: str | os.PathLike | None = None,
            resume: bool = False, initial_points: Sequence[dict[str, Any]] = (),
            max_iterations: int | None = None, progress: bool = True, desc: str = "PSO",
            problem: dict[str, Any] | None = None, early_stop: bool = True) -> PSOResult:
    """Minimise ``objective(params) -> cost`` over ``space``.

    objective: picklable callable on a dict of decoded parameter values (for process/Dask backends
        a module-level function or a dataclass instance with ``__call__``).
    backend: SerialBackend (default), ProcessBackend, DaskBackend; any with ``map`` in order.
    checkpoint: JSON file rewritten atomically after every iteration. With ``resume=True`` and an
        existing file, the run continues from it (ValueError if it was written for other settings).
    initial_points: parameter dicts that replace the first particles of the initial swarm (e.g. the
        untuned configuration, so the result is never worse than it). The random draws are the
        same with or without them.
    max_iterations: stop after this many iterations *in this call* (the result has complete=False);
        a later call with resume=True goes on.
    problem: JSON-able description of the objective, stored in the checkpoint fingerprint.
    early_stop: pass each particle's personal best as ``bound`` to objectives with
        ``supports_bound`` (see evaluate_one): same swarm trajectory and result, fewer simulated
        seconds; costs recorded above a particle's personal best may then be lower bounds.
    """
    backend = backend or SerialBackend()
    n, d = options.swarm_size, space.dim
    if len(initial_points) > n:
        raise ValueError(f"run_pso: {len(initial_points)} initial points for a swarm of {n}")
    fp = _fingerprint(space, options, seed, len(initial_points), problem, early_stop)
    ckpt = Path(checkpoint) if checkpoint is not None else None

    state: _State | None = None
    if resume and ckpt is not None and ckpt.exists():
        state = _State.from_json(ckpt.read_text(), fp, str(ckpt))
    if state is None:
        rng = np.random.default_rng(seed)
        x = rng.random((n, d))
        v = rng.uniform(-options.v_max, options.v_max, (n, d))
        for i, p in enumerate(initial_points):
            x[i] = space.encode(p)
        state = _State(iteration=0, rng=rng, x=x, v=v, pbest_x=x.copy(), pbest_f=np.full(n, np.inf),
                       gbest_x=x[0].copy(), gbest_f=math.inf, history=[], evaluated_x=[], evaluated_costs=[])

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=options.iterations, initial=state.iteration, desc=desc, unit="it", file=sys.stderr,
                   dynamic_ncols=True)
        if state.history:
            bar.set_postfix(best=f"{state.gbest_f:.6g}")
    done_here = 0
    try:
        while state.iteration < options.iterations:
            if max_iterations is not None and done_here >= max_iterations:
                break
            t0 = time.perf_counter()
            k = state.iteration  # updates so far; k >= 1 means move the swarm first
            w = float("nan")
            if k >= 1:
                w = options.inertia(k)
                r1 = state.rng.random((n, d))
                r2 = state.rng.random((n, d))
                v = (w * state.v + options.c1 * r1 * (state.pbest_x - state.x)
                     + options.c2 * r2 * (state.gbest_x[None, :] - state.x))
                v = np.clip(v, -options.v_max, options.v_max)
                x = state.x + v
                out = (x < 0.0) | (x > 1.0)
                x = np.clip(x, 0.0, 1.0)
                v[out] = 0.0  # absorbing wall
                state.x, state.v = x, v

            params = [space.decode(xi) for xi in state.x]
            bounds = None
            if early_stop and k >= 1:
                bounds = [float(b) for b in state.pbest_f]
            costs = np.asarray(backend.map(objective, params, bounds), dtype=float)
            if costs.shape != (n,):
                raise RuntimeError(f"backend returned {costs.shape} costs for {n} particles")
            bad = ~np.isfinite(costs)
            costs[bad] = options.penalty

            better = costs < state.pbest_f
            state.pbest_x[better] = state.x[better]
            state.pbest_f[better] = costs[better]
            i_best = int(np.argmin(state.pbest_f))  # first index on ties
            if state.pbest_f[i_best] < state.gbest_f:
                state.gbest_f = float(state.pbest_f[i_best])
                state.gbest_x = state.pbest_x[i_best].copy()
            state.iteration += 1
            done_here += 1
            state.evaluated_x.extend(state.x.tolist())
            state.evaluated_costs.extend(costs.tolist())
            state.history.append({
                "iteration": state.iteration, "best_cost": state.gbest_f,
                "iter_min": float(costs.min()), "iter_mean": float(costs.mean()),
                "inertia": None if math.isnan(w) else w, "n_penalised": int(np.sum(costs >= options.penalty)),
                "best_params": space.decode(state.gbest_x), "wall_s": time.perf_counter() - t0,
            })
            if ckpt is not None:
                atomic_write_text(ckpt, state.to_json(fp))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(best=f"{state.gbest_f:.6g}")
    finally:
        if bar is not None:
            bar.close()

    return PSOResult(best_params=space.decode(state.gbest_x), best_cost=state.gbest_f,
                     best_x=state.gbest_x.copy(), iterations_done=state.iteration,
                     complete=state.iteration >= options.iterations, seed=int(seed), options=options,
                     space=space, history=state.history,
                     evaluated_x=np.array(state.evaluated_x).reshape(-1, d),
                     evaluated_costs=np.array(state.evaluated_costs), meta={"problem": problem or {}})


def save_convergence_plot(result: PSOResult, path: str | os.PathLike, title: str = "PSO convergence") -> None:
    """PNG of the global best cost (and the iteration mean, clipped at the penalty) vs iteration (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    it = [h["iteration"] for h in result.history]
    fig = Figure(figsize=(6.4, 4.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(it, [h["best_cost"] for h in result.history], "o-", ms=3, label="global best")
    ax.plot(it, [h["iter_min"] for h in result.history], ".", ms=3, alpha=0.6, label="best of iteration")
    ax.set_xlabel("iteration (swarm evaluations)")
    ax.set_ylabel("objective J (normalised)")
    costs = [h["best_cost"] for h in result.history]
    if costs and min(costs) > 0 and max(costs) / min(costs) > 20:
        ax.set_yscale("log")
    ax.set_title(f"{title}\nswarm {result.options.swarm_size}, seed {result.seed}, "
                 f"best {result.best_cost:.5g}")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(str(path))


# --------------------------------------------------------------------------------------------
# Analytic test functions (module level so that they pickle to workers; used by tests and bench)
# --------------------------------------------------------------------------------------------
def sphere(params: dict[str, Any]) -> float:
    """sum(x_i^2); minimum 0 at the origin."""
    return float(sum(float(v) ** 2 for v in params.values()))


def rosenbrock(params: dict[str, Any]) -> float:
    """(1 - x)^2 + 100 (y - x^2)^2 on the parameters named x and y; minimum 0 at (1, 1)."""
    x, y = float(params["x"]), float(params["y"])
    return (1.0 - x) ** 2 + 100.0 * (y - x * x) ** 2


@dataclass(frozen=True)
class SlowObjective:
    """Wrap an analytic objective with a sleep per call (seconds): lets tests kill a run mid-way."""

    name: str = "sphere"
    sleep_s: float = 0.0

    def __call__(self, params: dict[str, Any]) -> float:
        if self.sleep_s > 0.0:
            time.sleep(self.sleep_s)
        return {"sphere": sphere, "rosenbrock": rosenbrock}[self.name](params)
