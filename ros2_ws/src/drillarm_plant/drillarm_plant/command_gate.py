"""What one valve accepts in real time, and when its watchdog centres it (SPEC 9.1, "Command age").

Plain Python, no rclpy: plant_node holds one :class:`CommandGate` per axis; the rule is the one a
valve driver on the machine must apply, so it is written down here once and tested on its own
(test_command_gate.py).

The rule: a command is valid for ``timeout_s`` after the due time of the sample it answers (its
stamp), not after its arrival. Hence

- a command whose stamp is already older than ``timeout_s`` when it arrives is refused
  (:attr:`Verdict.STALE`): a transport that delays or queues commands (asynchronous publication,
  a field bus that stalls) cannot re-open a valve that the watchdog has centred;
- a command stamped no later than the newest accepted one is refused
  (:attr:`Verdict.OUT_OF_ORDER`): a late duplicate never overrides a newer answer;
- a command whose sample is due more than ``future_s`` after its arrival is refused
  (:attr:`Verdict.FUTURE`): it answers no sample yet published, and accepting its stamp would make
  every real answer out of order;
- 0 A is accepted whatever its stamp (de-energising is always safe; the controller's "stale input:
  0 A" answers carry the stamp of the last sample it had). It extends the validity only as a fresh
  answer (a stamp newer than the newest accepted one, neither stale nor ahead), like any other
  command: a controller holding the arm with exactly 0 A (its standstill hold at rest) is there,
  while its repeated stale answers do not keep the watchdog off;
- the watchdog: once the newest accepted command is older than ``timeout_s`` the valve gets 0 A.

Times are seconds on one monotonic clock (the plant's ``time.monotonic``); the caller maps a stamp
to the due time of its sample.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum


class Verdict(StrEnum):
    """What :meth:`CommandGate.offer` did with a command."""

    APPLIED = "applied"
    CLAMPED = "clamped"            # applied at +-u_max
    NONFINITE = "nonfinite"        # refused: NaN or infinite current
    STALE = "stale"                # refused: its stamp is older than the timeout
    OUT_OF_ORDER = "out_of_order"  # refused: not newer than the newest accepted command
    FUTURE = "future"              # refused: stamped for a sample not yet due

    @property
    def applied(self) -> bool:
        return self in (Verdict.APPLIED, Verdict.CLAMPED)


@dataclass
class CommandGate:
    """Command acceptance and watchdog of one valve (see the module docstring).

    ``u_max``: current limit, A; ``timeout_s``: validity of a command after its stamp, s (the
    plant's ``watchdog_timeout_s``); ``history_s``: how long applied commands are kept for
    :meth:`replayed`, s; ``future_s``: how far a stamp's due time may lie after the arrival (clock
    mapping slack; one period), s.
    """

    u_max: float
    timeout_s: float
    history_s: float = 0.25
    future_s: float = 1e-3
    current: float = 0.0               # the held command, A
    valid_from: float = -math.inf      # the newest accepted command is valid for timeout_s from here, s
    newest_stamp: int = -1             # stamp of the newest accepted fresh command, ns
    # (arrival, current, valid_from after it) of the applied commands of the last history_s, oldest first
    history: deque = field(default_factory=deque)

    def start(self, now: float) -> None:
        """The run starts: the watchdog counts from ``now`` (no command can answer a sample yet)."""
        self.valid_from = now

    def offer(self, stamp_ns: int, due_s: float, arrival_s: float, u: float, record: bool = True) -> Verdict:
        """A command stamped ``stamp_ns`` (its sample was due at ``due_s``) arrives at ``arrival_s``;
        ``record``: keep it for :meth:`replayed` (a lockstep plant, which never catches up, does not).

        A stamp up to ``future_s`` ahead counts from its arrival: no stamp can stretch the watchdog."""
        if not math.isfinite(u):
            return Verdict.NONFINITE
        if u == 0.0:
            if (due_s - arrival_s <= self.future_s and stamp_ns > self.newest_stamp
                    and arrival_s - due_s <= self.timeout_s):  # a fresh answer: valid like any other
                self.newest_stamp = stamp_ns
                self.valid_from = max(self.valid_from, min(due_s, arrival_s))
            self._apply(0.0, arrival_s, record)
            return Verdict.APPLIED
        if due_s - arrival_s > self.future_s:
            return Verdict.FUTURE
        if stamp_ns <= self.newest_stamp:
            return Verdict.OUT_OF_ORDER
        if arrival_s - due_s > self.timeout_s:
            return Verdict.STALE
        verdict = Verdict.APPLIED
        if u > self.u_max or u < -self.u_max:
            u = self.u_max if u > 0 else -self.u_max
            verdict = Verdict.CLAMPED
        self.newest_stamp = stamp_ns
        self.valid_from = max(self.valid_from, min(due_s, arrival_s))
        self._apply(u, arrival_s, record)
        return verdict

    def _apply(self, u: float, arrival_s: float, record: bool) -> None:
        self.current = u
        if record:
            self.history.append((arrival_s, u, self.valid_from))

    def expired(self, now: float) -> bool:
        """True when the watchdog centres the valve at ``now``: the newest command is too old."""
        return now - self.valid_from > self.timeout_s

    def forget_before(self, stamp_ns: int) -> None:
        """Refuse every command stamped ``stamp_ns`` or earlier from now on (as out of order): the
        plant gave a lag up, so the due times of the samples before it are no longer known."""
        self.newest_stamp = max(self.newest_stamp, stamp_ns)

    def reset(self) -> None:
        """The valve was centred from outside (controller lost): 0 A, nothing valid, no history."""
        self.current = 0.0
        self.valid_from = -math.inf
        self.history.clear()

    def replayed(self, t_end: float) -> float:
        """Current over a catch-up period that ended at ``t_end``: the newest command applied by then,
        0 A if it was no longer valid then (SPEC 9.1: each period of a late tick gets the command
        that was the latest when it ended). Nothing kept from before ``t_end``: 0 A."""
        if not self.history:
            u, valid = self.current, self.valid_from
        else:
            u, valid = 0.0, -math.inf
            for arrival, ui, vi in self.history:  # oldest first
                if arrival > t_end:
                    break
                u, valid = ui, vi
        return u if u == 0.0 or t_end - valid <= self.timeout_s else 0.0

    def prune(self, now: float) -> None:
        """Forget applied commands older than ``history_s``, keeping the newest before the cutoff."""
        cutoff = now - self.history_s
        h = self.history
        while len(h) >= 2 and h[1][0] <= cutoff:
            h.popleft()
