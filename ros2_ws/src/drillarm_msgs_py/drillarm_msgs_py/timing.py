"""Wall-clock timing statistics of the real-time nodes (pure Python, no rclpy).

:class:`DelayStats` keeps a run-long histogram of a delay (s): how late a sample was
published after its due time, how long a controller tick came after the previous one, ...
``add`` costs one float multiply, one index and one increment (it runs once per period on
the hot path); quantiles are read from the cumulative counts when diagnostics go out.
Resolution ``bin_s`` (default 10 us) up to ``max_s`` (default 0.05 s); larger values land in
the last bin (a quantile that falls there reads as the true largest value, ``max``).
"""
from __future__ import annotations

import math

import numpy as np


class DelayStats:
    """Run-long distribution of a non-negative delay in s (negative values count as 0)."""

    __slots__ = ("bin_s", "_scale", "_last", "counts", "n", "max", "total")

    def __init__(self, bin_s: float = 1e-5, max_s: float = 0.05):
        if not (bin_s > 0 and max_s > bin_s):
            raise ValueError(f"need 0 < bin_s < max_s, got bin_s={bin_s!r}, max_s={max_s!r}")
        self.bin_s = float(bin_s)
        self._scale = 1.0 / self.bin_s
        self._last = int(math.ceil(max_s / bin_s))
        self.counts = np.zeros(self._last + 1, dtype=np.int64)
        self.n = 0
        self.max = 0.0
        self.total = 0.0

    def add(self, delay_s: float) -> None:
        """One observation, s."""
        if delay_s < 0.0:
            delay_s = 0.0
        i = int(delay_s * self._scale)
        self.counts[i if i < self._last else self._last] += 1
        self.n += 1
        self.total += delay_s
        if delay_s > self.max:
            self.max = delay_s

    def quantiles(self, qs: tuple[float, ...]) -> list[float]:
        """Upper edge of the bin holding each ``q`` quantile (0..1), s (capped at ``max``); 0 when empty."""
        if self.n == 0:
            return [0.0] * len(qs)
        acc = np.cumsum(self.counts)
        idx = np.searchsorted(acc, [max(q * self.n, 1) for q in qs])
        return [self.max if i >= self._last else min((int(i) + 1) * self.bin_s, self.max) for i in idx]

    def quantile(self, q: float) -> float:
        return self.quantiles((q,))[0]

    def count_above(self, threshold_s: float) -> int:
        """Observations above ``threshold_s`` (to bin resolution)."""
        i0 = int(threshold_s * self._scale) + 1
        return int(self.counts[i0:].sum()) if i0 <= self._last else 0

    def summary(self, prefix: str) -> dict[str, float]:
        """``{prefix}_p50_s, _p99_s, _max_s, _mean_s`` for a diagnostics status."""
        p50, p99 = self.quantiles((0.5, 0.99))
        mean = self.total / self.n if self.n else 0.0
        return {f"{prefix}_p50_s": p50, f"{prefix}_p99_s": p99, f"{prefix}_max_s": self.max,
                f"{prefix}_mean_s": mean}
