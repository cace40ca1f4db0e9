"""Offline runs shared by the test files of one session, pytest-xdist workers included.

Several files simulate the same shipped (scenario, configuration) pair: the 40 s paper runs of
pltv_mpc, pltv_mpc_nofric, pid and adrc are asserted on by test_claims and test_control_closed_loop.
The simulator is deterministic (bit for bit, tested), so the first file to ask for a run makes it
and the others read it back. A run is pickled into the session's shared temporary root under an
exclusive file lock per run, so a worker that asks for a run in progress waits for it instead of
making it twice. The root lives as long as the session's base temp (pytest clears it), so a
result never outlives the code that made it.

Runs are keyed by names only (a shipped scenario and configuration, the axes and the duration), so
only such runs may come through here; a test with its own scenario file or configuration object calls
:func:`simulate` itself.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import pickle
from pathlib import Path

from drillarm_plant.scenarios import load_scenario
from drillarm_sim.simulate import SimResult, simulate


def shared_root(tmp_path_factory) -> Path:
    """The session's temporary root, common to all xdist workers (each has its own basetemp below it)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    path = root / "shared_simulations"
    path.mkdir(exist_ok=True)
    return path


def shared_simulate(root: Path, scenario: str, config: str, *, axes: tuple[str, ...] | None = None,
                    duration_s: float | None = None) -> SimResult:
    """``simulate(scenario, config, axes=..., duration_s=...)``, made once per session (module docstring).
    ``axes=None`` is the scenario's axes, so a one-axis scenario shares its run with ``axes=(axis,)``."""
    if axes is None:
        axes = tuple(load_scenario(scenario).axes)
    key = repr((scenario, config, tuple(axes), duration_s))
    stem = root / hashlib.sha1(key.encode()).hexdigest()[:16]
    with open(stem.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = stem.with_suffix(".pkl")
        if done.exists():
            with open(done, "rb") as f:
                return pickle.load(f)
        res = simulate(scenario, config, axes=axes, duration_s=duration_s)
        tmp = stem.with_suffix(".tmp")
        with open(tmp, "wb") as f:
            pickle.dump(res, f, protocol=pickle.HIGHEST_PROTOCOL)
        tmp.replace(done)
        return res
