"""Valve dead-zone compensation u_c (SPEC 3, 4.2a; paper Eq. 6: x_v = k_v (u + u_c)).

The valve's overlap gives x_v = k_v sgn(i) max(|i| - u_dz, 0) (SPEC 2.1). The controllers
plan the *effective* current u (the part beyond the dead zone, x_v = k_v u) and command

    i = u + u_c(u)

- ``"hard"``:   u_c = sgn(u) u_dz (SPEC 3). Exact inverse, but i jumps by 2 u_dz whenever
  u crosses zero: with any mismatch or a u that dithers around zero (standstill!) the
  valve chatters between its two sides (SPEC 4.2a).
- ``"smooth"`` (default): u_c = u_dz tanh(u / width). Continuous; for |u| >> width it
  equals the hard law (error u_dz (1 - tanh) < 0.2 % of u_dz at |u| = 3.5 width). For
  |u| of the order of ``width`` it under-compensates, leaving a residual dead band of
  about 1.4 width, so tiny corrections at standstill do not open the valve. The
  controllers feed their observers the flow the valve really gives, ``effective(i)``,
  so the band is not mistaken for a disturbance (no integrator wind-up through it).
- ``"off"``: i = u.

All currents in A.
"""
from __future__ import annotations

import math

from numba import njit

MODES: tuple[str, ...] = ("off", "hard", "smooth")
"""Values of the ``deadzone.mode`` setting; the index is the mode code of the compiled functions."""
OFF, HARD, SMOOTH = 0, 1, 2


@njit(cache=True)
def dz_offset(mode, u_dz, width, u):
    """u_c(u), A (``mode``: OFF, HARD, SMOOTH)."""
    if mode == OFF or u_dz == 0.0:
        return 0.0
    if mode == HARD:
        return u_dz if u > 0 else -u_dz if u < 0 else 0.0
    return u_dz * math.tanh(u / width)


@njit(cache=True)
def dz_command(mode, u_dz, width, u):
    """Valve current i = u + u_c(u) for the effective current u, A."""
    return u + dz_offset(mode, u_dz, width, u)


@njit(cache=True)
def dz_effective(u_dz, i):
    """Effective current the (identified) valve gives for command i: sgn(i) max(|i| - u_dz, 0), A."""
    a = abs(i) - u_dz
    if a <= 0.0:
        return 0.0
    return a if i > 0 else -a


@njit(cache=True)
def dz_inverse(mode, u_dz, width, i):
    """The u whose command is i (the map u -> i is strictly increasing), A."""
    if mode == OFF or u_dz == 0.0:
        return i
    if mode == HARD:
        if abs(i) <= u_dz:
            return 0.0
        return i - math.copysign(u_dz, i)
    # Newton on g(u) = u + u_dz tanh(u/w) - i; g' >= 1, start from the hard inverse
    u = i - math.copysign(u_dz, i) if abs(i) > u_dz else i / (1.0 + u_dz / width)
    for _ in range(30):
        t = math.tanh(u / width)
        g = u + u_dz * t - i
        dg = 1.0 + u_dz * (1.0 - t * t) / width
        du = g / dg
        u -= du
        if abs(du) < 1e-15:
            break
    return u


class DeadZoneCompensator:
    """u -> i = u + u_c(u), and the identified valve law i -> effective current."""

    def __init__(self, u_dz: float, mode: str = "smooth", width: float = 1e-4):
        if mode not in MODES:
            raise ValueError(f"dead-zone mode must be one of {MODES}, got {mode!r}")
        if not (math.isfinite(u_dz) and u_dz >= 0):
            raise ValueError(f"u_dz must be a finite current >= 0 A, got {u_dz!r}")
        if not (math.isfinite(width) and width > 0):
            raise ValueError(f"dead-zone width must be a finite current > 0 A, got {width!r}")
        self.u_dz = float(u_dz)
        self.mode = mode
        self.code = MODES.index(mode)
        """The mode as the compiled functions take it (OFF, HARD, SMOOTH)."""
        self.width = float(width)

    def offset(self, u: float) -> float:
        """u_c(u), A."""
        return dz_offset(self.code, self.u_dz, self.width, float(u))

    def command(self, u: float) -> float:
        """Valve current i = u + u_c(u) for the effective current u, A."""
        return dz_command(self.code, self.u_dz, self.width, float(u))

    def effective(self, i: float) -> float:
        """Effective current the (identified) valve gives for command i: sgn(i) max(|i| - u_dz, 0)."""
        return dz_effective(self.u_dz, float(i))

    def inverse(self, i: float) -> float:
        """The u whose command is i (the map u -> i is strictly increasing), A."""
        return dz_inverse(self.code, self.u_dz, self.width, float(i))
