"""Typed /diagnostics records (drillarm_msgs_py.diagnostics, SPEC 8): the plant's announcement read
back from the strings a DiagnosticStatus carries, and the controller statuses as published.
Pure: the message round trip goes through the real conversions (no DDS)."""
from __future__ import annotations

import pytest
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py.diagnostics import PLANT_STATUS, ControllerStatus, PlantAnnouncement


def _through_a_status(values) -> dict[str, str]:
    return cv.diagnostic_values(cv.diagnostic_status(PLANT_STATUS, "drillarm", "OK", "realtime", values))


def test_announcement_round_trip_through_a_diagnostic_status():
    ann = PlantAnnouncement(clock_mode="realtime", period_s=0.001, stamp_origin_ns=1_797_435_536_192_890_590,
                            scenario="bolt_pattern", mode="realtime")
    back = PlantAnnouncement.from_values(_through_a_status({**ann.values(), "periods": 12}))
    assert back == ann  # the float period and the 19-digit origin survive the strings exactly


@pytest.mark.parametrize("values, field", [
    ({"clock_mode": "lockstep"}, "period_s"),                              # not announced
    ({"clock_mode": "lockstep", "period_s": "one ms"}, "period_s"),        # garbled
    ({"clock_mode": "lockstep", "period_s": "nan"}, "period_s"),           # not a period
    ({"clock_mode": "lockstep", "period_s": "-0.001"}, "period_s"),
    ({"clock_mode": "realtime", "stamp_origin_ns": "12.5e9"}, "stamp_origin_ns"),
    ({"period_s": "0.001"}, "clock_mode"),
])
def test_a_missing_or_garbled_field_reads_as_none(values, field):
    ann = PlantAnnouncement.from_values(_through_a_status(values))
    assert getattr(ann, field) is None
    assert PlantAnnouncement.from_values({}) == PlantAnnouncement(None, None, None)


def test_controller_status_is_published_and_compared_as_its_string():
    st = cv.diagnostic_status("controller_node/slew", "drillarm", "OK", "ok",
                              {"controller_status": str(ControllerStatus.FALLBACK)})
    got = cv.diagnostic_values(st)["controller_status"]
    assert got == "fallback" == ControllerStatus.FALLBACK
    assert ControllerStatus(got) is ControllerStatus.FALLBACK
