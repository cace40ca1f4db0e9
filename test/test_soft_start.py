"""The valve's re-engagement after a centring without DDS (drillarm_plant.soft_start, SPEC 8.2):
at most du_max per period up, for at least the soft-start length after the first new command and until
the valve has caught up; towards 0 A at once; inactive until a centring."""
from __future__ import annotations

from drillarm_plant.soft_start import REENGAGE_DU_A, REENGAGE_PERIODS, SoftStart

DU = REENGAGE_DU_A


def run(s: SoftStart, k0: int, commands: list[float], prev: float = 0.0) -> list[float]:
    out = []
    for i, c in enumerate(commands):
        prev = s.limit(k0 + i, c, prev)
        out.append(prev)
    return out


def test_inactive_until_centred():
    s = SoftStart()
    assert s.limit(0, 0.02, 0.0) == 0.02 and s.ramped == 0


def test_rises_at_most_du_max_per_period_until_caught_up():
    s = SoftStart()
    s.centred()
    s.command()
    u = run(s, 1000, [0.018] * (REENGAGE_PERIODS + 10))
    assert u[:4] == [DU, 2 * DU, 3 * DU, 0.018]  # 0.005, 0.010, 0.015, then caught up
    assert all(abs(b - a) <= DU + 1e-15 for a, b in zip([0.0, *u], u, strict=False))
    assert s.ramped == 3
    # active for REENGAGE_PERIODS after the first command, then off
    assert s.active is False and s.end is None
    assert s.limit(5000, -0.02, 0.018) == -0.02  # no longer limited


def test_sign_change_is_limited_and_de_energising_is_not():
    s = SoftStart()
    s.centred()
    s.command()
    assert s.limit(0, -0.02, 0.004) == 0.004 - DU   # through zero: limited
    assert s.limit(1, 0.0, 0.012) == 0.0            # to 0 A: at once
    assert s.limit(2, 0.003, 0.012) == 0.003        # towards 0 A: at once


def test_does_not_end_before_the_valve_has_caught_up():
    s = SoftStart()
    s.centred()
    s.command()
    s.limit(0, 0.001, 0.0)                           # the first command starts the count
    assert s.end == REENGAGE_PERIODS
    # after the minimum length, a command far from the applied current is still limited
    assert s.limit(REENGAGE_PERIODS + 5, 0.02, 0.0) == DU and s.active
    assert s.limit(REENGAGE_PERIODS + 6, DU + 0.001, DU) == DU + 0.001 and not s.active


def test_before_the_first_command_it_limits_but_does_not_count():
    s = SoftStart()
    s.centred()
    assert s.limit(0, 0.02, 0.0) == DU and s.end is None  # no new command yet: no end set
    s.centred()  # centred again: starts over
    assert s.active and not s.fresh
