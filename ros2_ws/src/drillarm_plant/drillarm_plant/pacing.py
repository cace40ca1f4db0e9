"""Wall-clock pacing of the plant in real time and free run (SPEC 9.1): absolute deadlines, catch-up,
and giving up a lag.

Plain Python, no rclpy (plant_node holds one :class:`WallPacer`; test_pacing.py tests it alone).
Period k is due at ``origin_wall + (k - origin_k) Ts`` on the monotonic clock, so a late tick does
not move later deadlines (no drift). A tick integrates every period that has come due; a lag of
more than ``max_lag_s`` is given up instead: all but the newest due period are dropped and the
origin moves by as much (the plant's stamps move with it, so they stay on the wall clock).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple


class Tick(NamedTuple):
    """What one timer tick has to do: integrate ``steps`` periods; ``dropped`` periods were given up."""

    steps: int
    dropped: int = 0


@dataclass
class WallPacer:
    """Absolute 1-period deadlines from an origin (see the module docstring). Times in s."""

    period_s: float
    max_lag_s: float
    origin_wall: float = 0.0   # monotonic time period origin_k was due
    origin_k: int = 0

    def restart(self, now: float, k: int) -> None:
        """Pacing starts (or resumes, after lockstep) at period ``k`` due ``now``."""
        self.origin_wall, self.origin_k = now, k

    def due(self, k: float) -> float:
        """Monotonic time period ``k`` is due (``k`` may be fractional: a foreign stamp)."""
        return self.origin_wall + (k - self.origin_k) * self.period_s

    def tick(self, now: float, k: int) -> Tick:
        """The plant is at period ``k`` at ``now``: how many periods to integrate."""
        steps = self.origin_k + int((now - self.origin_wall) / self.period_s) - k
        if steps <= 0:
            return Tick(0)
        if steps * self.period_s > self.max_lag_s:
            drop = steps - 1  # these periods are not simulated
            self.origin_k -= drop
            return Tick(1, drop)
        return Tick(steps)
