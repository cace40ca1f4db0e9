"""Re-engagement of a centred valve (SPEC 8.2 "Soft start"): after a controller loss or a watchdog
trip the applied current may rise (or change sign) by at most ``du_max`` per period, for ``periods``
after the first new command and until it has caught up with the command; moving towards 0 A is never
limited. A restarted or returning controller cannot jump the valve, even when its first answers come
late and the plant applies only the latest.

Plain Python, no rclpy: plant_node holds one :class:`SoftStart` per axis (test_soft_start.py).
"""
from __future__ import annotations

from dataclasses import dataclass

REENGAGE_DU_A = 0.005
"""Largest rise of the applied current per period during a soft start, A (the controller's du_max,
SPEC 4.2)."""
REENGAGE_PERIODS = 100
"""Shortest soft start after the first new command, periods (the controller's first answers come
late)."""


@dataclass
class SoftStart:
    """The soft start of one valve (see the module docstring)."""

    du_max: float = REENGAGE_DU_A
    periods: int = REENGAGE_PERIODS
    active: bool = False      # re-engaging after a centring
    fresh: bool = False       # a valid command has come since the centring
    end: int | None = None    # period index where it may end (set by the first new command)
    ramped: int = 0           # periods whose current it limited (diagnostics)

    def centred(self) -> None:
        """The valve was centred: the next commands re-engage with the soft start."""
        self.active, self.fresh, self.end = True, False, None

    def command(self) -> None:
        """A valid command has come."""
        self.fresh = True

    def limit(self, k: int, c: float, prev: float) -> float:
        """The current to apply in period ``k`` for the command ``c`` after ``prev`` was applied, A."""
        if not self.active:
            return c
        if self.fresh:
            if self.end is None:
                self.end = k + self.periods
            # ends once the valve has caught up with the command (a ramp cut short would let the next
            # command jump the valve, e.g. when lockstep resumes in the middle of it)
            if k >= self.end and abs(c - prev) <= self.du_max:
                self.active, self.end = False, None
                return c
        if c == 0.0 or (c * prev >= 0.0 and abs(c) <= abs(prev)):
            return c  # de-energising: at once
        u = min(max(c, prev - self.du_max), prev + self.du_max)
        if u != c:
            self.ramped += 1
        return u
