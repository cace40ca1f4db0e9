"""Controller protocol shared by ESO + LTV-MPC, PID and ADRC (brief: shared interfaces).

Units: positions in rad (slew gear angle) or m (pitch cylinder stroke), pressures in Pa,
valve current in A (SPEC 0). The loop contract (brief): at sample k the caller passes the
measurement taken at t_k and the reference positions at t_k, t_k + Ts, ..., t_k + N Ts
(N >= ``preview``); ``step`` returns the valve current held over [t_k, t_k + Ts].

Every controller is a deterministic function of its inputs: no wall clock enters the
math; the solve time is measured separately and lands in ``diagnostics`` only.

A controller's ``diagnostics`` is one :class:`StepDiagnostics`, overwritten in place every step (a
typed record, not a new dict per period): the supervisor, the simulator and controller_node read
its fields by name, so a misspelt one is an AttributeError, not a silent default.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from drillarm_msgs_py.diagnostics import ControllerStatus

from .kernels import reference_status as _reference_status

AXES: tuple[str, ...] = ("slew", "pitch")
"""The two closed loops (SPEC 0)."""


Z_SIZE = 4
"""Length of the estimate in :attr:`StepDiagnostics.z` (ESO/ADRC extended state z1..z4, SPEC 4.1)."""


@dataclass(slots=True)
class StepDiagnostics:
    """What a controller says about its last step (SPEC 4.2a, 8). One instance per controller,
    overwritten in place by every step; fields a controller does not have keep their defaults."""

    status: ControllerStatus = ControllerStatus.OK
    solve_time_s: float = 0.0
    """Wall time of the whole step, s (never enters the control law)."""
    fallbacks: int = 0
    """QP failures so far (MPC; the fallback command was applied)."""
    rejected_inputs: int = 0
    """Non-finite measurements dropped so far."""
    z: np.ndarray = field(default_factory=lambda: np.full(Z_SIZE, np.nan))
    """The estimate after the step (rad or m and its derivatives, disturbance); NaN: none (PID)."""
    has_z: bool = False
    holding: bool = False
    """The standstill supervisor holds the axis (SPEC 4.2a): no QP this period."""
    qp_status: str = ""
    """The QP solver's status of this period ('' without a QP, 'hold' in a hold)."""
    qp_solve_time_s: float = 0.0
    """The QP solver's own solve time, s."""
    qp_run_time_s: float = 0.0
    """The QP backend's whole call, s (MPC with DAQP after its first period: the compiled period,
    QP build and plan included)."""
    iterations: int = 0
    u_effective_A: float = 0.0
    """The current the valve gives after its dead zone (model units), A."""
    stuck: bool = False
    friction_ff: float = 0.0
    hold_entries: int = 0
    slips: int = 0
    hold_force_target: float = 0.0
    noise_sigma: float = 0.0
    reason: str = ""
    """Why the divergence monitor fired (PID, ADRC), '' otherwise."""

    def set_z(self, z) -> None:
        """Copy the estimate ``z`` (length Z_SIZE) into the record (no allocation)."""
        self.z[:] = z
        self.has_z = True


@runtime_checkable
class Controller(Protocol):
    """What every axis controller offers (brief, shared interfaces)."""

    preview: int
    """How many future reference samples the controller wants (ref length >= preview + 1)."""
    diagnostics: StepDiagnostics
    """The last step's record (overwritten in place)."""

    def reset(self, position: float, p1: float, p2: float) -> None:
        """Start at rest at ``position`` (rad or m) with chamber pressures p1, p2 (Pa)."""
        ...

    def step(self, position: float, p1: float, p2: float, ref: np.ndarray) -> float:
        """Valve current in A for [t_k, t_k + Ts]; ``ref`` = reference positions from t_k on."""
        ...


def check_axis(axis: str) -> str:
    """Return ``axis`` or raise ValueError naming the valid axes."""
    if axis not in AXES:
        raise ValueError(f"unknown axis {axis!r}; expected one of {AXES}")
    return axis


def check_reference(ref: np.ndarray, preview: int) -> np.ndarray:
    """Validate a reference preview: finite, 1-D, at least preview + 1 samples.

    Raises ValueError with the reason before any controller state is touched, so a bad
    call loses nothing (brief, rules).
    """
    return check_reference_status(ref, preview)[0]


def check_reference_status(ref: np.ndarray, preview: int) -> tuple[np.ndarray, bool]:
    """:func:`check_reference` plus whether ref[0..preview] stands still (all equal)."""
    r = ref if type(ref) is np.ndarray and ref.dtype == np.float64 else np.asarray(ref, dtype=float)
    if r.ndim == 0:
        r = r.reshape(1)
    if r.ndim != 1:
        raise ValueError(f"ref must be 1-D (positions at t_k, t_k+Ts, ...), got shape {r.shape}")
    if r.shape[0] < preview + 1:
        raise ValueError(f"ref needs at least preview + 1 = {preview + 1} samples, got {r.shape[0]}")
    status = _reference_status(r, preview)
    if status == 0:
        raise ValueError("ref contains non-finite values")
    return r, status == 2


def finite_measurement(position: float, p1: float, p2: float) -> bool:
    """True when all three measured values are finite numbers (dropouts arrive as NaN)."""
    try:
        return math.isfinite(position) and math.isfinite(p1) and math.isfinite(p2)
    except TypeError:
        return False


def clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


class DivergenceMonitor:
    """Flags a loop as 'unstable' (sticky) instead of letting it crash (brief, acceptance).

    Unstable when a state of the controller becomes non-finite, or when the tracking error has
    stayed above ``max_error`` (rad or m) for ``window`` samples without shrinking
    (``|e_k| > max_error``, ``|e_{k-window}| > max_error`` and ``|e_k| >= |e_{k-window}|``).
    Why not ``|e| > max_error`` alone: the first sample after a reference step has ``|e|`` = the
    step height, so a step larger than the bound flagged a healthy loop; the error of a loop
    that works a large step off shrinks, that of a diverging loop (or one pinned at a stop far
    from the reference) does not. The flag lands in ``diagnostics['status']``; the output
    stays finite (the caller clamps it and replaces non-finite values by 0 A).
    """

    def __init__(self, max_error: float, window: int = 500):
        if not (math.isfinite(max_error) and max_error > 0):
            raise ValueError(f"max_error must be a finite bound > 0, got {max_error!r}")
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"window must be an integer number of samples >= 1, got {window!r}")
        self.max_error = float(max_error)
        self.window = window
        self._hist: deque[float] = deque(maxlen=window + 1)
        self.unstable = False
        self.reason = ""

    def reset(self) -> None:
        self.unstable = False
        self.reason = ""
        self._hist.clear()

    def check(self, error: float, *states: float) -> bool:
        if not self.unstable:
            if not math.isfinite(error) or any(not math.isfinite(s) for s in states):
                self.unstable, self.reason = True, "non-finite controller state"
                return True
            e = abs(error)
            self._hist.append(e)
            if e > self.max_error and len(self._hist) == self.window + 1:
                e_old = self._hist[0]
                if e_old > self.max_error and e >= e_old:
                    self.unstable = True
                    self.reason = (f"|error| {e:.3g} > {self.max_error:.3g} for {self.window} samples "
                                   f"without shrinking (was {e_old:.3g})")
        return self.unstable


def safe_current(i: float, u_max: float) -> float:
    """Finite current within +-u_max (non-finite -> 0 A: NaN never reaches the valve)."""
    if not math.isfinite(i):
        return 0.0
    return clamp(i, -u_max, u_max)
