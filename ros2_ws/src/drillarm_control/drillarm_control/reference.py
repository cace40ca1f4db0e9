"""Reference preview on the control sample grid, shared by controller_node and the offline loop.

:class:`ReferenceTable` evaluates an axis reference (any object with
``reference(t) -> (position, ...)``, e.g. a scenario's axis) once on the whole sample grid
t = n period_ns 1e-9 and hands out preview slices; drillarm_sim.simulate and controller_node
use the same table, so lockstep equals offline bit for bit.
"""
from __future__ import annotations

import numpy as np


class ReferenceTable:
    """Reference positions on the sample grid t = n period_ns 1e-9 (n = 0 .. n_samples + preview)."""

    def __init__(self, axis_scenario, period_ns: int, n_samples: int, preview: int):
        self.preview = int(preview)
        n = np.arange(n_samples + preview + 1, dtype=np.int64)
        self.t = (n * int(period_ns)) * 1e-9
        self.pos = np.ascontiguousarray(axis_scenario.reference(self.t)[0], dtype=float)

    def at(self, k: int) -> np.ndarray:
        """Positions at t_k .. t_k + preview Ts (a view)."""
        return self.pos[k: k + self.preview + 1]
