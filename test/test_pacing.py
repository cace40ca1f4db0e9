"""The plant's wall-clock pacing without DDS (drillarm_plant.pacing, SPEC 9.1): absolute deadlines,
every due period integrated on a late tick, a lag beyond MAX_LAG_S given up."""
from __future__ import annotations

from drillarm_plant.pacing import Tick, WallPacer

TS = 1e-3
MAX_LAG = 0.25


def test_deadlines_are_absolute():
    p = WallPacer(TS, MAX_LAG)
    p.restart(10.0, 0)
    assert p.due(0) == 10.0 and p.due(1000) == 11.0 and p.due(0.5) == 10.0 + 0.5 * TS
    # a late tick does not move later deadlines
    assert p.tick(10.0035, 0) == Tick(3)
    assert p.due(1000) == 11.0


def test_nothing_due_nothing_to_do():
    p = WallPacer(TS, MAX_LAG)
    p.restart(5.0, 7)
    assert p.tick(5.0, 7) == Tick(0)
    assert p.tick(5.0009, 7) == Tick(0)
    assert p.tick(5.0011, 7) == Tick(1)
    assert p.tick(5.0011, 8) == Tick(0)  # already integrated


def test_a_lag_within_the_limit_is_caught_up_beyond_it_given_up():
    p = WallPacer(TS, MAX_LAG)
    p.restart(0.0, 0)
    assert p.tick(0.2495, 0) == Tick(249)                    # 249 ms behind: all integrated
    p2 = WallPacer(TS, MAX_LAG)
    p2.restart(0.0, 0)
    t = p2.tick(1.0005, 0)                                    # 1 s behind: given up
    assert t == Tick(1, 999)
    # the origin moved by the dropped periods: the one integrated stands for the newest due (1.0 s)
    assert p2.due(1) == 1.0 and p2.tick(1.0015, 1) == Tick(1)


def test_restart_resumes_from_the_plant_period():
    p = WallPacer(TS, MAX_LAG)
    p.restart(0.0, 0)
    p.restart(100.0, 4000)  # free run after lockstep: period 4000 is due now
    assert p.due(4000) == 100.0 and p.tick(100.0021, 4000) == Tick(2)
