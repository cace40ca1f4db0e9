"""Tracking metrics of one axis over one run (SPEC 6, paper section 4.1). Pure numpy.

With the tracking error ``e_k = r_k - y_k`` sampled at the control period (``t_k``, s):

- ``MEAE = mean_k |e_k|``                          (rad or m)
- ``SDAE = std_k |e_k|``, **population** standard deviation (``ddof = 0``, divide by N)
- ``IAE  = integral |e| dt  ~= sum_k |e_k| dt_k``        (rad s or m s)
- ``ITAE = integral t |e| dt ~= sum_k t_k |e_k| dt_k``   (rad s^2 or m s^2)
- ``max_abs_error = max_k |e_k|``, ``final_abs_error = |e_{N-1}|``
- ``rms_current_A = sqrt(mean_k u_k^2)``, ``peak_current_A = max_k |u_k|`` (A)

Integration rule (used everywhere in the project): **left rectangle, zero-order hold**.
Sample ``k`` holds over ``[t_k, t_k + dt_k)`` with ``dt_k = t_{k+1} - t_k``; the last sample
holds for one control period (``period_s``, else the median sample spacing). That is how the
sampled loop actually holds its values (SPEC "Time"), and it makes ``IAE = T * MEAE`` exactly
for uniform sampling over a run of ``N`` samples, ``T = N * Ts`` (what the paper's "ITAE"
column is, see SPEC 6 Note). For a constant error ``e`` with ``t_k = k Ts``:
``IAE = e T`` and ``ITAE = e Ts^2 N (N - 1) / 2 = e T (T - Ts) / 2`` (-> ``e T^2 / 2``).

``t`` is used as given: pass time since the start of the run (``t_0 = 0``) so that ITAE
weights the error by elapsed time.

Constraint violations (optional): ``u_violations`` counts samples with ``|u_k| > u_max``,
``du_violations`` counts steps with ``|u_k - u_{k-1}| > du_max`` (SPEC 4.2 limits), both with
a relative tolerance of 1e-9 so a command sitting exactly on its limit is not a violation.
"""
from __future__ import annotations

import numpy as np

METRIC_KEYS: tuple[str, ...] = ("MEAE", "SDAE", "ITAE", "IAE", "max_abs_error", "final_abs_error",
                                "rms_current_A", "peak_current_A")
"""Keys every ``compute_metrics`` result has (SPEC 6); violation counts are added on request."""

_LIMIT_RTOL = 1e-9


def _as_1d(name: str, x: object, n: int | None) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} has {a.shape[0]} samples but t has {n}")
    bad = int(np.count_nonzero(~np.isfinite(a)))
    if bad:
        raise ValueError(f"{name} has {bad} non-finite value(s) (NaN/inf); metrics need clean samples")
    return a


def hold_intervals(t: np.ndarray, period_s: float | None = None) -> np.ndarray:
    """``dt_k`` of the left-rectangle rule: ``t_{k+1} - t_k``, the last one ``period_s``
    (else the median spacing). Raises ValueError unless ``t`` is strictly increasing."""
    t = np.asarray(t, dtype=float)
    d = np.diff(t)
    if np.any(d <= 0.0):
        raise ValueError("t must be strictly increasing (one sample per control period)")
    if period_s is None:
        if d.size == 0:
            raise ValueError("a single sample needs period_s to define its hold interval")
        period_s = float(np.median(d))
    if not (np.isfinite(period_s) and period_s > 0.0):
        raise ValueError(f"period_s must be a positive finite number, got {period_s!r}")
    return np.append(d, period_s)


def compute_metrics(t: object, r: object, y: object, u: object, *, u_max: float | None = None,
                    du_max: float | None = None, period_s: float | None = None) -> dict[str, float]:
    """Metrics of SPEC 6 for one axis (see the module docstring for the definitions).

    Args:
        t: sample times in s (strictly increasing; time since the start of the run).
        r: reference position at ``t`` (rad or m).
        y: actual (true) position at ``t`` (same unit as ``r``).
        u: valve current at ``t`` in A.
        u_max: current limit in A; when given, ``u_violations`` is added.
        du_max: per-period current-change limit in A; when given, ``du_violations`` is added.
        period_s: control period in s (hold interval of the last sample); default: the
            median sample spacing.

    Returns:
        dict with METRIC_KEYS (floats, SI units) and the requested violation counts (ints).

    Raises:
        ValueError: empty, mis-shaped, non-finite or non-increasing input.
    """
    t_a = _as_1d("t", t, None)
    n = t_a.shape[0]
    if n == 0:
        raise ValueError("no samples: metrics need at least one sample")
    r_a = _as_1d("r", r, n)
    y_a = _as_1d("y", y, n)
    u_a = _as_1d("u", u, n)
    dt = hold_intervals(t_a, period_s)

    abs_e = np.abs(r_a - y_a)
    out: dict[str, float] = {
        "MEAE": float(np.mean(abs_e)),
        "SDAE": float(np.std(abs_e, ddof=0)),
        "ITAE": float(np.sum(t_a * abs_e * dt)),
        "IAE": float(np.sum(abs_e * dt)),
        "max_abs_error": float(np.max(abs_e)),
        "final_abs_error": float(abs_e[-1]),
        "rms_current_A": float(np.sqrt(np.mean(u_a * u_a))),
        "peak_current_A": float(np.max(np.abs(u_a))),
    }
    if u_max is not None:
        if not u_max > 0.0:
            raise ValueError(f"u_max must be positive, got {u_max!r}")
        out["u_violations"] = int(np.count_nonzero(np.abs(u_a) > u_max * (1.0 + _LIMIT_RTOL)))
    if du_max is not None:
        if not du_max > 0.0:
            raise ValueError(f"du_max must be positive, got {du_max!r}")
        out["du_violations"] = int(np.count_nonzero(np.abs(np.diff(u_a)) > du_max * (1.0 + _LIMIT_RTOL)))
    return out


def dwell_end_errors(t: np.ndarray, r: np.ndarray, y: np.ndarray, settle_s: float) -> list[float]:
    """max |r - y| over the last ``settle_s`` of every dwell (reference constant for at least
    2 ``settle_s``), rad or m: how far each hold ends off its target (delay table, SPEC 4.5)."""
    still = np.concatenate([[False], np.diff(r) == 0.0])
    out, k, n = [], 0, r.size
    while k < n:
        if still[k]:
            j = k
            while j + 1 < n and still[j + 1]:
                j += 1
            if t[j] - t[k] >= 2.0 * settle_s:
                sel = (t >= t[j] - settle_s) & (t <= t[j])
                out.append(float(np.max(np.abs(r[sel] - y[sel]))))
            k = j + 1
        else:
            k += 1
    return out
