"""Analytic hierarchy process (Saaty) for the weights of the improved PSO objective (SPEC 4.3).

A pairwise comparison matrix ``A`` (``A[i, j]`` = how much more important criterion ``i`` is
than criterion ``j`` on Saaty's 1..9 scale, ``A[j, i] = 1 / A[i, j]``, ``A[i, i] = 1``) is
reduced to weights by its principal (Perron) eigenvector ``A w = lambda_max w``, normalised
to ``sum(w) = 1``. Consistency index ``CI = (lambda_max - n) / (n - 1)``, consistency ratio
``CR = CI / RI(n)`` with Saaty's random index ``RI``; the judgements are accepted only for
``CR < 0.1``.

The project's matrix (criteria in the order of the objective's terms
``[tracking (ITAE), actuator protection (int u^2 dt), steady-state accuracy (|y(T)-y_ref|)]``,
priority tracking > steady-state accuracy > actuator protection, paper section 4.1)::

                 tracking  actuator  steady
    tracking        1         5         2      tracking is "strongly" more important than
    actuator       1/5        1        1/3     protecting the valve and "weakly" more than
    steady         1/2        3         1      steady-state accuracy; steady-state accuracy
                                               is "moderately" more important than protection.

It gives ``w = (0.582, 0.109, 0.309)``, ``lambda_max = 3.004``, ``CR = 0.003``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Saaty's random consistency index RI(n) (mean CI of random reciprocal matrices), n = 1..10.
RANDOM_INDEX: dict[int, float] = {1: 0.0, 2: 0.0, 3: 0.58, 4: 0.90, 5: 1.12, 6: 1.24, 7: 1.32,
                                  8: 1.41, 9: 1.45, 10: 1.49}

#: Acceptance limit of the consistency ratio (Saaty).
CR_LIMIT = 0.1

#: Criteria of the improved objective, in the order of its terms (SPEC 4.3).
OBJECTIVE_CRITERIA: tuple[str, ...] = ("tracking", "actuator", "steady_state")

#: The project's judgements (see the module docstring): tracking > steady state > actuator.
OBJECTIVE_MATRIX: tuple[tuple[float, ...], ...] = (
    (1.0, 5.0, 2.0),
    (1.0 / 5.0, 1.0, 1.0 / 3.0),
    (1.0 / 2.0, 3.0, 1.0),
)


@dataclass(frozen=True)
class AHPResult:
    """Outcome of an AHP evaluation.

    weights: principal eigenvector, normalised to sum 1 (dimensionless).
    lambda_max: principal eigenvalue (>= n for a reciprocal matrix).
    ci: consistency index (lambda_max - n) / (n - 1).
    cr: consistency ratio ci / RI(n) (0 for n <= 2, which is always consistent).
    criteria: names of the criteria, in matrix order.
    """

    weights: tuple[float, ...]
    lambda_max: float
    ci: float
    cr: float
    criteria: tuple[str, ...]

    def as_dict(self) -> dict[str, float]:
        return dict(zip(self.criteria, self.weights, strict=True))

    def describe(self) -> str:
        ws = ", ".join(f"{c}={w:.4f}" for c, w in zip(self.criteria, self.weights, strict=True))
        return f"AHP weights: {ws}; lambda_max={self.lambda_max:.4f}, CI={self.ci:.4f}, CR={self.cr:.4f}"


def ahp_weights(matrix, criteria: tuple[str, ...] | None = None, cr_limit: float = CR_LIMIT) -> AHPResult:
    """Weights of a pairwise comparison matrix by the principal eigenvector (numpy.linalg.eig).

    Raises ValueError if the matrix is not square, not positive, not reciprocal
    (``A[j, i] * A[i, j] = 1`` within 1e-9), larger than the RI table, or if ``CR >= cr_limit``.
    """
    a = np.asarray(matrix, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 1:
        raise ValueError(f"AHP: the comparison matrix must be square, got shape {a.shape}")
    n = a.shape[0]
    if n not in RANDOM_INDEX:
        raise ValueError(f"AHP: no random index for n={n} criteria (supported 1..{max(RANDOM_INDEX)})")
    if not np.all(np.isfinite(a)) or np.any(a <= 0.0):
        raise ValueError("AHP: all comparison entries must be finite and > 0")
    if not np.allclose(a * a.T, 1.0, rtol=0.0, atol=1e-9):
        raise ValueError("AHP: the comparison matrix must be reciprocal (A[j,i] = 1/A[i,j], A[i,i] = 1)")
    if criteria is None:
        criteria = tuple(f"c{i + 1}" for i in range(n))
    if len(criteria) != n:
        raise ValueError(f"AHP: {len(criteria)} criteria names for a {n}x{n} matrix")

    vals, vecs = np.linalg.eig(a)
    i = int(np.argmax(vals.real))  # Perron root: real, largest, with a positive eigenvector
    lam = float(vals[i].real)
    w = np.abs(vecs[:, i].real)
    w = w / w.sum()
    ci = (lam - n) / (n - 1) if n > 1 else 0.0
    ci = max(ci, 0.0)  # rounding can give -1e-16 for a perfectly consistent matrix
    ri = RANDOM_INDEX[n]
    cr = ci / ri if ri > 0.0 else 0.0
    if cr >= cr_limit:
        raise ValueError(f"AHP: judgements inconsistent, CR={cr:.4f} >= {cr_limit} (CI={ci:.4f}, "
                         f"lambda_max={lam:.4f}); revise the comparison matrix")
    return AHPResult(weights=tuple(float(x) for x in w), lambda_max=lam, ci=ci, cr=cr,
                     criteria=tuple(criteria))


def objective_weights() -> AHPResult:
    """The improved objective's weights (w1 tracking, w2 actuator, w3 steady state) from OBJECTIVE_MATRIX."""
    return ahp_weights(OBJECTIVE_MATRIX, OBJECTIVE_CRITERIA)
