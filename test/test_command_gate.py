"""The valve's command age rule and watchdog without DDS (drillarm_plant.command_gate, SPEC 9.1).

A command is valid for the timeout after the due time of the sample it answers: one older on
arrival is refused, an out-of-order one is refused, 0 A always goes through, and the watchdog
centres the valve once the newest accepted command is older than the timeout. The transport cases
are the ones a queueing transport produces (asynchronous publication, a stalled field bus): a
backlog that arrives after the watchdog has centred the valve must not re-open it.
"""
from __future__ import annotations

import math

import pytest
from drillarm_plant.command_gate import CommandGate, Verdict

TS = 1e-3          # period, s
NS = 1_000_000     # period, ns
TIMEOUT = 0.05     # plant default watchdog_timeout_s
U_MAX = 0.020


def gate() -> CommandGate:
    g = CommandGate(U_MAX, TIMEOUT, history_s=0.25, future_s=TS)
    g.start(0.0)
    return g


def offer(g: CommandGate, k: int, arrival: float, u: float) -> Verdict:
    """The answer to sample k (due at k Ts) arriving at ``arrival``."""
    return g.offer(k * NS, k * TS, arrival, u)


def test_fresh_commands_are_applied_and_clamped():
    g = gate()
    assert offer(g, 0, 0.0008, 0.004) is Verdict.APPLIED and g.current == 0.004
    assert offer(g, 1, 0.0019, 0.5) is Verdict.CLAMPED and g.current == U_MAX
    assert offer(g, 2, 0.0027, -0.5) is Verdict.CLAMPED and g.current == -U_MAX
    assert offer(g, 3, 0.0031, math.nan) is Verdict.NONFINITE and g.current == -U_MAX  # last valid kept
    assert offer(g, 4, 0.0042, math.inf) is Verdict.NONFINITE


def test_a_command_older_than_the_timeout_on_arrival_is_refused():
    g = gate()
    offer(g, 0, 0.001, 0.004)
    # answers sample 10, arrives 51 ms after its due time: refused, the held command stays
    assert offer(g, 10, 0.010 + TIMEOUT + 1e-3, 0.008) is Verdict.STALE and g.current == 0.004
    # exactly at the timeout it is still valid
    assert offer(g, 11, 0.011 + TIMEOUT, 0.006) is Verdict.APPLIED and g.current == 0.006


def test_out_of_order_and_duplicate_commands_are_refused():
    g = gate()
    offer(g, 5, 0.006, 0.004)
    assert offer(g, 5, 0.0065, 0.009) is Verdict.OUT_OF_ORDER
    assert offer(g, 4, 0.007, 0.009) is Verdict.OUT_OF_ORDER
    assert g.current == 0.004


def test_zero_is_always_accepted_and_extends_validity_only_as_a_fresh_answer():
    g = gate()
    offer(g, 10, 0.011, 0.004)
    # the controller's "stale input: 0 A" answers carry the stamp of its last sample, long ago:
    # applied, but the watchdog trips on time
    for t in (0.03, 0.06, 0.2):
        assert offer(g, 10, t, 0.0) is Verdict.APPLIED and g.current == 0.0
    assert not g.expired(0.010 + TIMEOUT) and g.expired(0.010 + TIMEOUT + 1e-6)
    # 0 A stamped with an old sample that was never answered: applied, and it keeps nothing valid
    g2 = gate()
    offer(g2, 0, 0.0005, 0.004)
    assert offer(g2, 1, 0.001 + TIMEOUT + 0.01, 0.0) is Verdict.APPLIED
    assert g2.expired(0.001 + TIMEOUT + 0.01)
    # fresh 0 A answers (a controller holding the arm at rest with exactly 0 A) keep the valve's
    # commands valid, sample after sample, as non-zero ones do
    g3 = gate()
    for k in range(200):
        assert offer(g3, k, k * TS + 3e-4, 0.0) is Verdict.APPLIED
        assert not g3.expired(k * TS + 3e-4)
    assert not g3.expired(199 * TS + TIMEOUT) and g3.expired(199 * TS + TIMEOUT + 1e-6)
    # and a non-zero answer after them must still be newer than the newest 0 A
    assert offer(g3, 199, 0.1995, 0.004) is Verdict.OUT_OF_ORDER
    assert offer(g3, 200, 0.2003, 0.004) is Verdict.APPLIED


def test_watchdog_counts_from_the_stamp_not_the_arrival():
    g = gate()
    offer(g, 100, 0.100 + 0.040, 0.004)  # came 40 ms late: valid until 0.150, not 0.190
    assert not g.expired(0.100 + TIMEOUT - 1e-9)
    assert g.expired(0.100 + TIMEOUT + 1e-6)


def test_a_stamp_slightly_ahead_counts_from_its_arrival():
    g = gate()
    assert g.offer(10_500_000, 0.0105, 0.010, 0.004) is Verdict.APPLIED  # due 0.5 ms after arrival
    assert g.expired(0.010 + TIMEOUT + 1e-6)


def test_a_stamp_from_the_future_is_refused_and_blocks_nothing():
    g = gate()
    assert offer(g, 10_000, 0.010, 0.004) is Verdict.FUTURE  # stamped 10 s ahead of its arrival
    assert g.current == 0.0 and g.newest_stamp == -1
    assert offer(g, 11, 0.0112, 0.003) is Verdict.APPLIED  # the real answers still go through


def test_forget_before_refuses_earlier_answers():
    g = gate()
    offer(g, 5, 0.0055, 0.004)
    g.forget_before(300 * NS)  # a lag was given up after sample 300
    assert offer(g, 200, 0.2002, 0.006) is Verdict.OUT_OF_ORDER and g.current == 0.004
    assert offer(g, 301, 0.3012, 0.006) is Verdict.APPLIED


def test_watchdog_counts_from_the_start():
    g = CommandGate(U_MAX, TIMEOUT)
    g.start(5.0)
    assert not g.expired(5.0 + TIMEOUT) and g.expired(5.0 + TIMEOUT + 1e-6)


@pytest.mark.parametrize("backlog_delay_s", [0.060, 0.200, 1.0])
def test_a_backlog_after_a_dead_controller_never_reopens_the_valve(backlog_delay_s):
    """The controller answered samples 0..499 and died; its last commands were queued and arrive
    ``backlog_delay_s`` after their stamps (the watchdog has centred the valve by then)."""
    g = gate()
    for k in range(450):
        assert offer(g, k, k * TS + 3e-4, 0.005).applied
    t_trip = 449 * TS + TIMEOUT + 1e-6
    assert g.expired(t_trip)
    g.current = 0.0  # the plant centres it (plant_node._wall_tick)
    for k in range(450, 500):
        arrival = k * TS + backlog_delay_s
        assert offer(g, k, arrival, 0.005) is Verdict.STALE
        assert g.current == 0.0 and g.expired(arrival)


def test_replay_gives_each_catch_up_period_the_command_valid_then():
    g = gate()
    offer(g, 0, 0.0005, 0.001)
    offer(g, 1, 0.0015, 0.002)
    offer(g, 2, 0.0025, 0.003)
    assert g.replayed(0.0010) == 0.001
    assert g.replayed(0.0020) == 0.002
    assert g.replayed(0.0030) == 0.003
    assert g.replayed(0.0004) == 0.0  # nothing had arrived then
    # a period that ended after the newest command had expired gets 0 A
    assert g.replayed(0.002 + TIMEOUT + 1e-6) == 0.0
    g.prune(1.0)  # keeps the newest before the cutoff
    assert len(g.history) == 1 and g.history[0][1] == 0.003


def test_reset_forgets_everything():
    g = gate()
    offer(g, 0, 0.0005, 0.004)
    g.reset()
    assert g.current == 0.0 and g.expired(0.001) and not g.history and g.replayed(0.001) == 0.0
    # the stamp order is kept across a reset: an old answer stays refused
    assert offer(g, 0, 0.002, 0.004) is Verdict.OUT_OF_ORDER
