"""plant_node's own parameters as schemas (drillarm_msgs_py.schema): type, default, unit, range and
description declared once; plant_node declares them (``node_support.declare_group``), validation and
the README table derive from them. The sensor settings are :class:`drillarm_plant.sensors.SensorParams`
(``sensors.*``, default: the scenario's); :class:`PlantOverrides` are ``plant.*``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

from drillarm_description.params import PlantParams
from drillarm_msgs_py.diagnostics import CLOCK_MODES
from drillarm_msgs_py.schema import setting
from drillarm_msgs_py.topics import AXES


@dataclass(frozen=True)
class PlantRunSettings:
    """How plant_node runs its scenario (SPEC 8, 8.2, 9.1); parameters without a prefix."""

    scenario: str = setting("paper_slew", "scenario name (drillarm_plant/scenarios) or path to a YAML file")
    clock_mode: str = setting("lockstep", "lockstep (simulated time, publishes /clock, one period per "
                              "complete answer) or realtime (wall-clock timer, latest command held)",
                              choices=CLOCK_MODES)
    period_s: float = setting(1e-3, "control period Ts", unit="s", range=(1e-5, 1.0))
    duration_s: float = setting(0.0, "run length (0 = the scenario's duration_s)", unit="s", range=(0.0, 1e7))
    seed: int = setting(0, "seed of the sensor noise and dropouts", range=(0, 2 ** 31 - 1))
    lockstep_timeout_s: float = setting(
        1.0, "lockstep: wall time to wait for the commands of a sample before the controller counts as lost "
        "(valves centred, free run)", unit="s", range=(1e-3, 3600.0), read_only=False)
    watchdog_timeout_s: float = setting(
        0.05, "realtime / free run: a command is valid this long after the stamp of the sample it answers; "
        "one older on arrival is refused (stale_commands), and a valve whose newest command is older is "
        "centred (watchdog, SPEC 9.1)", unit="s", range=(1e-4, 3600.0), read_only=False)
    wait_for_subscribers: int = setting(1, "start only when every sensor topic has this many matched "
                                        "subscriptions (launcher: 2 with the recorder)", range=(0, 1000))
    wait_for_publishers: int = setting(1, "... and every valve_current topic this many publishers",
                                       range=(0, 1000))
    wait_for_truth_subscribers: int = setting(0, "... and every ground_truth topic this many subscriptions "
                                              "(launcher: 1, the recorder)", range=(0, 1000))
    start_delay_s: float = setting(0.5, "after the wait conditions hold, wait this much longer (wall) so the "
                                   "other endpoints of the same nodes (ground truth, /clock) match too",
                                   unit="s", range=(0.0, 3600.0))
    exit_at_end: bool = setting(False, "lockstep: exit 0 at the end of the scenario (false: stay, sim time "
                                "paused, diagnostics 'ended' every second); a realtime plant always exits "
                                "at the end", read_only=False)
    play_reference: bool = setting(True, "scenario player: each new subscriber of /drillarm/trajectory gets "
                                   "the rest of the scenario's reference from the plant's time (SPEC 4.6); "
                                   "false = the arm is commanded from elsewhere")


@dataclass(frozen=True)
class SensorSilenceFault:
    """Fault injection, off by default (``fault.sensor_silence.*``): one axis's position sensor
    publishes nothing for plant times t_k in [start_s, start_s + duration_s) (WARN at start, counted
    as ``silenced_samples``)."""

    axis: str = setting("", "FAULT INJECTION: axis whose position sensor publishes nothing during the "
                        "window ('' = off; an axis of the scenario)", choices=("", *AXES))
    start_s: float = setting(0.0, "FAULT INJECTION: window start, plant time t_k", unit="s", range=(0.0, 1e7))
    duration_s: float = setting(0.0, "FAULT INJECTION: window length", unit="s", range=(0.0, 1e7))


_NOMINAL = PlantParams()


@dataclass(frozen=True)
class PlantOverrides:
    """The plant's off-nominal scale factors (default: the scenario's, ``PlantParams.scaled``) and a
    few physical values (default: drillarm_description's nominal plant), parameters ``plant.*``."""

    J_t_scale: float = setting(1.0, "scale factor of the slew inertia J_t (default: the scenario's)",
                               range=(1e-3, 1e3))
    beta_e_scale: float = setting(1.0, "scale factor of the bulk modulus (default: the scenario's)",
                                  range=(1e-3, 1e3))
    friction_scale: float = setting(1.0, "scale factor of every friction coefficient (default: the "
                                    "scenario's)", range=(1e-3, 1e3))
    dead_zone_scale: float = setting(1.0, "scale factor of the valve dead zone u_dz (default: the "
                                     "scenario's)", range=(1e-3, 1e3))
    p_s: float = setting(_NOMINAL.fluid.p_s, "supply pressure", unit="Pa", range=(0.0, 1e12))
    beta_e: float = setting(_NOMINAL.fluid.beta_e, "nominal bulk modulus (before beta_e_scale)", unit="Pa",
                            range=(0.0, 1e12))
    u_max: float = setting(_NOMINAL.valve.u_max, "valve current limit (commands are clamped to +-u_max)",
                           unit="A", range=(0.0, 1e12))
    u_dz: float = setting(_NOMINAL.valve.u_dz, "nominal dead-zone half-width (before dead_zone_scale)",
                          unit="A", range=(0.0, 1e12))
    F_0: float = setting(_NOMINAL.pitch.F_0, "static load on the cylinder opposing extension", unit="N",
                         range=(-1e12, 1e12))

    SCALES: ClassVar[tuple[str, ...]] = ("J_t_scale", "beta_e_scale", "friction_scale", "dead_zone_scale")
    PHYSICAL: ClassVar[dict[str, str]] = {"p_s": "fluid", "beta_e": "fluid", "u_max": "valve",
                                          "u_dz": "valve", "F_0": "pitch"}
    """PlantParams section of each physical value."""

    def params(self) -> PlantParams:
        """The nominal PlantParams with the physical values of this group (validated)."""
        secs: dict[str, dict[str, float]] = {}
        for name, sec in self.PHYSICAL.items():
            secs.setdefault(sec, {})[name] = getattr(self, name)
        p = replace(_NOMINAL, **{s: replace(getattr(_NOMINAL, s), **kv) for s, kv in secs.items()})
        p.validate()
        return p
