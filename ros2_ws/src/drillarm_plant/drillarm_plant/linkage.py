"""Pitch linkage (SPEC 2.5, paper Eq. 22 re-derived).

Triangle with sides a, b and the cylinder of length c + y, where c is the cylinder length
at y = 0 (included angle beta). Law of cosines: (c + y)^2 = a^2 + b^2 - 2ab cos(beta + dtheta),
so dtheta = arccos(cos(beta) - (y^2 + 2 c y) / (2 a b)) - beta (rad).
"""
from __future__ import annotations

import numpy as np
from drillarm_description.params import LinkageParams


def joint_angle(y: float | np.ndarray, linkage: LinkageParams | None = None) -> float | np.ndarray:
    """Pitch joint angle dtheta (rad) for cylinder stroke ``y`` (m); 0 at y = 0."""
    lk = linkage or LinkageParams()
    c = lk.c
    arg = np.cos(lk.beta) - (np.square(y) + 2.0 * c * np.asarray(y)) / (2.0 * lk.a * lk.b)
    if np.any(np.abs(arg) > 1.0):
        raise ValueError(f"stroke {y!r} m is outside what the linkage geometry allows")
    out = np.arccos(arg) - lk.beta
    return float(out) if np.ndim(out) == 0 else out


def stroke(dtheta: float | np.ndarray, linkage: LinkageParams | None = None) -> float | np.ndarray:
    """Inverse of ``joint_angle``: stroke y (m) for joint angle ``dtheta`` (rad)."""
    lk = linkage or LinkageParams()
    length = np.sqrt(lk.a ** 2 + lk.b ** 2 - 2 * lk.a * lk.b * np.cos(lk.beta + np.asarray(dtheta)))
    out = length - lk.c
    return float(out) if np.ndim(out) == 0 else out
