"""Typed records of what the nodes say on /diagnostics (SPEC 8): the status names, the
controller's status values, and the plant's announcement.

The nodes publish ``diagnostic_msgs/DiagnosticArray`` (string key/values, conversions.py). What a
reader acts on is typed here, once, for the writer and every reader: a misspelt key or status is
an AttributeError at import, not a ``.get(key, default)`` that falls back silently.

- :class:`ControllerStatus`: the ``status`` of a controller's last step (``controller_status`` in
  the axis's status). A ``StrEnum``, so it is published, logged and compared as its string.
- :class:`PlantAnnouncement`: the plant's clock mode, period and stamp origin (SPEC 8, "Mode
  agreement"), which a controller must agree with before it commands the valve, and the
  scenario a recorder learns from it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

PLANT_STATUS = "plant_node"
"""Name of the plant's node-level status (the announcement and the run's timing figures)."""
RECORDER_STATUS = "recorder"
"""Name of the recorder's status (messages, gaps, losses)."""
CONTROLLER_PREFIX = "controller_node/"
"""Start of the name of every status controller_node publishes."""


def plant_axis_status(axis: str) -> str:
    """Name of the plant's status of ``axis`` (its valve: commands, refusals, watchdog)."""
    return f"{PLANT_STATUS}/{axis}"


def controller_status(axis: str) -> str:
    """Name of the controller's status of ``axis`` (its step, supervision and timing)."""
    return f"{CONTROLLER_PREFIX}{axis}"


def trajectory_status(axis: str) -> str:
    """Name of the controller's trajectory status of ``axis`` (SPEC 4.6)."""
    return f"{CONTROLLER_PREFIX}{axis}/trajectory"
CLOCK_MODES = ("lockstep", "realtime")
"""The two clock modes of the graph (SPEC 8): the choices of plant_node's and controller_node's
``clock_mode``, and what the plant announces."""


class ControllerStatus(StrEnum):
    """The status of a controller's last step (``diagnostics["status"]``, SPEC 4.2a, 8)."""

    OK = "ok"
    FALLBACK = "fallback"
    """The QP failed; the MPC applied its fallback command (SPEC 4.2)."""
    REJECTED_INPUT = "rejected_input"
    """A non-finite measurement was dropped; the last command holds."""
    SENSOR_LOST = "sensor_lost"
    """Too many dropouts in a row: valve closed, estimator reset at the last good position."""
    ESTIMATOR_RESET = "estimator_reset"
    """A non-finite estimate: valve closed, estimator reset at the measurement."""
    UNSTABLE = "unstable"
    """The divergence monitor fired (PID, ADRC)."""


@dataclass(frozen=True)
class PlantAnnouncement:
    """What the plant announces in its ``plant_node`` status, once before the first sample and in
    every later diagnostics message (SPEC 8, "Mode agreement").

    Units: period in s, stamp origin in ns (wall clock; 0 in lockstep, where stamps are sim time).
    A field that a plant does not announce, or announces garbled, is None when read
    (:meth:`from_values`): a reader decides what a missing field means (SPEC 8).
    """

    clock_mode: str | None
    """``lockstep`` or ``realtime``."""
    period_s: float | None
    """The plant's period, s."""
    stamp_origin_ns: int | None
    """Wall time of t = 0 in realtime (moves when the plant gives up periods), 0 in lockstep."""
    scenario: str | None = None
    """The scenario the plant runs."""
    mode: str | None = None
    """The run's phase: waiting, lockstep, realtime, free_run, ended."""

    def values(self) -> dict[str, Any]:
        """The key/values the plant publishes (the fields it knows)."""
        return {k: v for k, v in (("mode", self.mode), ("clock_mode", self.clock_mode),
                                  ("period_s", self.period_s), ("scenario", self.scenario),
                                  ("stamp_origin_ns", self.stamp_origin_ns)) if v is not None}

    @classmethod
    def from_values(cls, values: dict[str, str]) -> PlantAnnouncement:
        """Read from a status's key/values (strings, conversions.diagnostic_values)."""
        mode = values.get("clock_mode") or None
        try:
            period = float(values["period_s"])
            period = period if math.isfinite(period) and period > 0 else None
        except (KeyError, ValueError):
            period = None
        try:
            origin = int(values["stamp_origin_ns"])
        except (KeyError, ValueError):
            origin = None
        return cls(clock_mode=mode, period_s=period, stamp_origin_ns=origin,
                   scenario=values.get("scenario") or None, mode=values.get("mode") or None)
