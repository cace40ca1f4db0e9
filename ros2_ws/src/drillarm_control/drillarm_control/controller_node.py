"""controller_node: the ROS 2 adapter of the drillarm controllers (SPEC 4, 8).

``ros2 run drillarm_control controller_node --ros-args -p controller:=pltv_mpc``
``ros2 run drillarm_control controller_node --ros-args --params-file tuned.yaml`` (tuner output as is)

One controller per axis of ``axes`` (default both), built by
:func:`drillarm_control.configs.make_controller` from the named configuration and the per-axis
parameters ``<axis>.<section>.<key>`` (declared from the configuration, so a parameter file of
the configs/tuner layout loads as is; type, description, unit and range of each from its section's
schema fields, e.g. ``ltv_mpc.MPCParams``: ``node_support.declare_setting``). A wrong type or a value
out of range is refused with the reason; an int or a number written as a string (``1e-07``, as
``ros2 param load`` re-reads a dump) is taken for a double.

Targets (SPEC 4.6): ``/drillarm/trajectory`` (trajectory_msgs/JointTrajectory, joints ``slew`` /
``pitch``) spliced into each axis's reference by :mod:`drillarm_control.axis_reference` (the code
the offline loop uses too); a single point at time_from_start 0 is a goal (a planned move within
``<axis>.motion.*``). Until a trajectory arrives the axis holds the position measured at its first
sample. Progress per axis on ``/drillarm/<axis>/trajectory_status`` (latched) and in
``/diagnostics``; refusals are logged with the reason and change nothing. ``~/enable``
(std_srvs/SetBool) and the parameter ``motion_enabled`` switch execution: disabled, trajectories
are refused and a move in progress is stopped within the limits.

Subscribes per axis ``/drillarm/<axis>/sensor`` and ``.../pressure``; publishes
``.../valve_current`` (stamped with the sample it answers), ``.../reference`` (r, r_dot at
that sample), ``.../estimate`` (ESO z1..z4, controllers with an ESO), ``.../trajectory_status``
and ``/diagnostics``.

Timing (protocols in docs/SPEC.md):

- lockstep (``clock_mode: lockstep``, SPEC 8 "Lockstep trigger"): the period-k command is computed
  when the complete sample set of t_k (sensor and pressure, both stamped t_k) has arrived, never
  on a timer, so u_k comes from y_k exactly as in ``simulate`` and the DDS run reproduces the
  offline run bit for bit; a set that stays incomplete for ``stale_timeout_s`` (wall) is answered
  with 0 A. The node needs no ROS clock (``use_sim_time`` is forced off, no ``/clock``
  subscription): commands and diagnostics carry the stamps of the samples they answer;
- realtime (``clock_mode: realtime``, SPEC 9.1): ``realtime_trigger: arrival`` (default) answers
  each sample set in the callback that completes it, with a tick every ``STALE_CHECK_PERIOD_S``
  for stale or incomplete input; ``timer`` paces the loop with a phase-aligned wall-clock timer
  (kept for comparison). Reference time = sample stamp - the plant's ``stamp_origin_ns``.
  ``deadline_misses``, ``skipped_samples`` and ``response_time_*`` are in /diagnostics; the
  process runs with the ``realtime.*`` settings (drillarm_msgs_py.realtime);
- mode agreement (SPEC 8): no command before the plant's announcement of ``clock_mode``,
  ``period_s`` and ``stamp_origin_ns``; a plant in the other mode or with another period is
  refused (ERROR naming the parameter, no command, exit code 2).

Bad input: a non-finite or implausible measurement (position beyond the axis range by more
than ``POSITION_MARGIN`` of the range, a pressure outside ``PRESSURE_RANGE_PA``; counted in
``rejected_inputs`` = ``rejected_nonfinite`` + ``rejected_out_of_range``), or no fresh
sensor/pressure sample within ``stale_timeout_s``, gives 0 A and an ERROR diagnostic at once;
when good data returns the controller is re-initialised from the current measurement
(bumpless restart, ``reset``: u starts from 0 A, rate-limited by du_max) and control
resumes. A reference outside the axis limits is clipped and counted.
A non-finite controller output is replaced by 0 A and counted. All of this, and the counters of
/diagnostics, is :class:`drillarm_control.supervision.AxisSupervisor` (pure, unit-tested without
DDS); this node judges only what needs the wall clock (stale input, timing) and logs and publishes
what a step reports. Invalid parameters (e.g.
Nc > Np, a negative weight, a zero rate) are refused with the reason: at start the node
logs it and exits with code 2; at run time the set is refused and the old value kept.
"""
from __future__ import annotations

import math
import sys
import time
from copy import copy

import numpy as np
from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import local_link, qos, topics
from drillarm_msgs_py.diagnostics import (
    CLOCK_MODES,
    PLANT_STATUS,
    PlantAnnouncement,
    controller_status,
    trajectory_status,
)
from drillarm_msgs_py.node_support import (
    NodeSpec,
    ParameterError,
    add_number_coercion,
    declare_group,
    declare_realtime,
    declare_setting,
    float_range,
    group_update,
    run_nodes,
)
from drillarm_msgs_py.types import MESSAGE_TYPES
from rcl_interfaces.msg import (
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool

from .axis_reference import Activity, AxisReference, ReferenceSet, TrajectoryOptions
from .configs import (
    KINDS,
    config_from_parameters,
    flatten_axis,
    list_configs,
    load_config,
    make_controller,
    same_controllers,
    section_class,
)
from .model import build_model
from .motion import MotionSettings, axis_limits, default_motion
from .supervision import AxisSupervisor, Event, EventKind, InputFault
from .trajectory import AxisTrajectory, TrajectoryPoint

TRIGGERS = ("arrival", "timer")
"""Real time: what starts a control step (parameter realtime_trigger)."""
STALE_CHECK_PERIOD_S = 0.002
"""Real time, arrival trigger: period of the tick that catches stale input (0 A after stale_timeout_s) and
sample sets whose pressure sample was lost, s."""
STALE_TIMEOUT_S = {"realtime": 0.05, "lockstep": 0.5}
"""Default of stale_timeout_s per clock_mode, s (see the parameter's description)."""
DIAG_EVERY_STEPS = 100
"""Diagnostics in lockstep: every this many control steps."""
DIAG_WALL_PERIOD_S = 0.1
"""Diagnostics in real time (and when no samples come): 10 Hz wall."""
SUPERVISE_PERIOD_S = 0.01
"""Wall-clock supervision (stale sample sets in lockstep, diagnostics), s."""
DEFAULT_BY_KIND = {"eso_mpc": "pltv_mpc", "pid": "pid", "adrc": "adrc"}
"""Base configuration when a parameter file names only its kind."""
RUNTIME = ("rate_hz", "stale_timeout_s")
MATCH_WAIT_S = 2.0
"""Before its first command the node waits up to this long for the plant's subscription to match."""
READER_DEPTH = 1
"""Reader queue of the sample topics: only the newest sample counts. In lockstep the plant has one
sample out at a time; a controller that fell behind (a free-running plant after a restart, a
stall in real time) goes on from the newest sample instead of working through a backlog whose
answers the plant would apply in a burst (a current jump at the valve)."""
READY_WAIT_S = 30.0
"""With wait_for_subscribers > 0: subscribe to the samples after at most this long anyway, s."""
PLANT_MODE_WAIT_S = 0.5
"""Wait this long (wall, from the first sample) for the plant's clock_mode announcement before going on
in this node's own mode (a plant that announces nothing, e.g. a test's stand-in), s. Shorter than the
plant's lockstep_timeout_s (1 s), so a lockstep plant still gets its first answer."""
ORIGIN_WAIT_S = 0.5
"""Real time: wait this long (wall) for the plant's stamp_origin_ns before using the first sample's stamp."""
ALIGN_MARGIN = 0.25
"""Real time: ticks come this fraction of a period after the mean arrival of the samples."""
ALIGN_AFTER_SAMPLES = 200
"""Real time: first phase alignment after this many samples (the mean arrival delay has settled)."""
REALIGN_PERIOD_S = 5.0
"""Real time: re-align the timer phase this often, s."""


class _Axis:
    """One axis loop in the node: its supervision (``sup``: controller, bad-input state, counters), the
    latest inputs and the ROS-side bookkeeping."""

    def __init__(self, sup: AxisSupervisor):
        self.name = sup.name
        self.sup = sup
        self.ref: AxisReference | None = None
        self.motion: MotionSettings | None = None
        self.status_key: tuple = ()
        self.refusal_latest = False       # the newest trajectory event was a refusal
        self.s_ns = -1                    # latest sensor stamp, sim/wall ns
        self.y = math.nan
        self.s_wall = -math.inf           # monotonic arrival time of the latest sensor sample
        self.p_ns = -1
        self.p1 = self.p2 = math.nan
        self.p_wall = -math.inf
        self.pending_ns = -1              # newest stamp seen (sensor or pressure)
        self.pending_wall = 0.0           # when it first arrived
        self.answered_ns = -1             # stamp of the last sample answered
        self.matched = False
        self.waiting = False              # real time: answer the next sample on arrival (tick found none)


class ControllerNode(Node):
    """See the module docstring."""

    def __init__(self, **kw):
        super().__init__("controller_node", **kw)
        self.done = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._declare()
        self.config = self._build_config(self._flat)
        self.ax: dict[str, _Axis] = {}
        for a in self.axes:
            m = build_model(a)
            self.ax[a] = _Axis(AxisSupervisor(a, m.y_min, m.y_max, lockstep=self.clock_mode == "lockstep"))
            self.ax[a].motion = self._motion[a]
        self._install_controllers(self.config, self.axes, warm_up=True)
        for a, ax in self.ax.items():
            ax.ref = AxisReference(a, axis_limits(a, ax.motion), ax.motion, self.period_ns,
                                   ax.sup.ctrl.preview, self.trajectory_options)
        self.refs = ReferenceSet({a: ax.ref for a, ax in self.ax.items()})
        for ax in self.ax.values():
            ax.sup.attach(self.refs)
        self.refs.set_enabled(self.motion_enabled, None)
        # real time: stamped trajectories before the stamp origin is known
        self._early_trajectories: list = []
        self._got_trajectory: set[str] = set()
        self._last_trajectory: tuple | None = None
        self.step_count = 0
        self._last_diag_wall = time.monotonic()
        self._origin_ns: int | None = 0 if self.clock_mode == "lockstep" else None
        self._plant_origin_ns: int | None = None
        self._plant_mode: str | None = None     # clock_mode announced by plant_node on /diagnostics
        self._mode_agreed = False               # the plant announced this node's mode and period
        self._mode_assumed = False              # no announcement within PLANT_MODE_WAIT_S: own mode assumed
        self._mode_wait_since: float | None = None
        self.exit_code = 0
        self._first_sample: tuple[int, float] | None = None   # (stamp ns, monotonic arrival)
        self._timer = None
        self._align_timer = None
        self._arrivals = 0                # real time: sensor samples received (all axes)
        self._delay_avg_s: float | None = None   # mean arrival delay (receipt - stamp), s
        self._next_align = 0.0
        self._make_endpoints()
        add_number_coercion(self)   # an int or '1e-07' for a double parameter (ros2 param set / load)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(SUPERVISE_PERIOD_S, self._supervise, clock=self._steady)
        if self.clock_mode == "realtime":
            self._timer = self.create_timer(self._tick_period_s(), self._tick, clock=self._steady)
        self.get_logger().info(
            f"controller {self.config.name} ({self.config.kind}) on {', '.join(self.axes)}, "
            f"{self.clock_mode} at {self.rate_hz:g} Hz; targets from {topics.TRAJECTORY}"
            + (", motion disabled" if not self.motion_enabled else ""))

    # --- parameters -----------------------------------------------------------------------
    def _param(self, name: str, default, description: str, *, read_only: bool = True, frange=None,
                choices: tuple[str, ...] | None = None):
        d = ParameterDescriptor(name=name, description=description, read_only=read_only)
        if frange is not None:
            d.floating_point_range = float_range(*frange)
        if choices:
            d.additional_constraints = "one of: " + ", ".join(choices)
        try:
            value = self.declare_parameter(name, default, d).value
        except ParameterException as exc:
            raise ParameterError(f"parameter {name}: {exc}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"parameter {name} must be finite, got {value!r}")
        if choices and value not in choices:
            raise ParameterError(f"parameter {name} must be one of {choices}, got {value!r}")
        return value

    def _declare(self) -> None:
        P = self._param
        axes = P("axes", list(topics.AXES), "controlled axes (slew, pitch); each holds the position "
                 "measured at "
                 "its first sample until a trajectory arrives on /drillarm/trajectory")
        bad = [a for a in axes if a not in topics.AXES]
        if bad or not axes or len(set(axes)) != len(axes):
            raise ParameterError(f"parameter axes must list distinct axes of {list(topics.AXES)}, "
                                 f"got {list(axes)}")
        self.axes = tuple(a for a in topics.AXES if a in axes)
        self._motion = {a: declare_group(self, f"{a}.motion.", MotionSettings, default_motion(a))
                        for a in self.axes}
        self.trajectory_options = declare_group(self, "trajectory.", TrajectoryOptions)
        self.motion_enabled = P("motion_enabled", True, "execute trajectories (false: refuse them and stop "
                                "a move "
                                "in progress within the motion limits; also ~/enable)", read_only=False)
        self.await_trajectory = P("await_trajectory", False, "subscribe to the samples only once a "
                                  "trajectory "
                                  "for every controlled axis has come (a scenario run: the reference "
                                  "is there "
                                  "from the first sample, as offline)")
        self.clock_mode = P("clock_mode", "lockstep", "lockstep (answer each sample of the sim-time plant) "
                            "or realtime (wall-clock timer at rate_hz)", choices=CLOCK_MODES)
        self.realtime_settings = declare_realtime(self, self.clock_mode == "realtime")
        self.rate_hz = P("rate_hz", 1000.0, "control rate, Hz (Ts = 1/rate_hz; lockstep: must equal the "
                         "plant's 1/period_s)", read_only=False, frange=(1e-3, 1e5))
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.trigger = P("realtime_trigger", "arrival", "realtime: 'arrival' answers each sample set the "
                         "moment it is complete (sensor and pressure of one stamp; a tick every "
                         "STALE_CHECK_PERIOD_S checks for stale or incomplete input), 'timer' on a "
                         "phase-aligned wall-clock timer at rate_hz (SPEC 9.1)", choices=TRIGGERS)
        self.wait_subs = P("wait_for_subscribers", 0, "subscribe to the samples only when each output topic "
                           "(valve_current, reference, estimate) has this many matched subscriptions (up to "
                           "READY_WAIT_S); launcher: 1, the recorder, so the plant, which waits for the "
                           "controller's and the recorder's sample subscriptions, starts only when the bag "
                           "will miss no command. 0 = at once")
        self.stale_timeout_s = P("stale_timeout_s", STALE_TIMEOUT_S[self.clock_mode],
                                 "no fresh sensor/pressure sample for this long (wall) -> 0 A and ERROR, s "
                                 "(default realtime 0.05; lockstep 0.5, below the plant's 1 s lockstep "
                                 "timeout: a lockstep sample set is complete when both its messages "
                                 "arrived, however long the scheduler took, so a short timeout would make "
                                 "the run depend on the load)",
                                 read_only=False, frange=(1e-4, 3600.0))
        # not read-only so that the resolved values can be shown; run-time changes are refused
        ctrl_name = P("controller", "", "named configuration (" + ", ".join(list_configs()) + ") or a YAML "
                      "path; empty = from a parameter file (inherits, else config_name if shipped, else the "
                      "kind's default), else pltv_mpc. Set at start only", read_only=False)
        kind = P("kind", "", "controller kind (eso_mpc, pid, adrc), e.g. from a parameter file; empty = the "
                 "configuration's. Set at start only", read_only=False)
        cfg_name = P("config_name", "", "name of the configuration (from a parameter file)", read_only=False)
        inherits = P("inherits", "", "base configuration of a parameter file that gives only what differs "
                     "(shipped name or absolute path); its values are the defaults")
        P("description", "", "description of the configuration (informational)")
        if kind and kind not in KINDS:
            raise ParameterError(f"parameter kind must be one of {KINDS}, got {kind!r}")
        try:
            if ctrl_name:
                base = load_config(ctrl_name)
                if kind and kind != base.kind:
                    raise ParameterError(f"parameter kind={kind!r} contradicts controller={ctrl_name!r} "
                                         f"(kind {base.kind!r})")
            elif inherits:
                base = load_config(inherits)
                if kind and kind != base.kind:
                    raise ParameterError(f"parameter kind={kind!r} contradicts inherits={inherits!r} "
                                         f"(kind {base.kind!r})")
            elif kind:
                same = cfg_name in list_configs() and load_config(cfg_name).kind == kind
                base = load_config(cfg_name if same else DEFAULT_BY_KIND[kind])
            else:
                base = load_config(cfg_name if cfg_name in list_configs() else "pltv_mpc")
        except ValueError as exc:
            raise ParameterError(f"parameter controller: {exc}") from None
        self.kind = base.kind
        self.config_label = (cfg_name or base.name) if not ctrl_name else base.name
        self.set_parameters([Parameter("controller", value=ctrl_name or self.config_label),
                             Parameter("kind", value=self.kind),
                             Parameter("config_name", value=self.config_label)])
        missing = [a for a in self.axes if a not in base.axes]
        if missing:
            raise ParameterError(f"configuration {base.name!r} has no section for axis/axes {missing} "
                                 "(set axes "
                                 "to the axes it has)")
        # the tuning keys <axis>.<section>.<key>: type, description, unit and range from the section's
        # schema fields (drillarm_control.configs.section_class), defaults from the configuration
        self._flat: dict[str, object] = {}
        for a in base.axes:
            for name, default in flatten_axis(base, a).items():
                _, sec, key = name.split(".")
                self._flat[name] = declare_setting(self, name, section_class(self.kind, sec), key, default)

    def _build_config(self, flat: dict):
        try:
            return config_from_parameters(dict(flat), self.kind, name=self.config_label)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None

    def _install_controllers(self, config, axes, warm_up: bool = False,
                             period_s: float | None = None) -> None:
        """Build (and validate) the controllers of ``axes``; ParameterError leaves the old ones."""
        ts = (self.period_ns if period_s is None else int(round(period_s * 1e9))) / 1e9
        built = {}
        try:
            for a in axes:
                built[a] = make_controller(a, config, plant_params=None, period_s=ts)
                if warm_up:  # JIT compile / first-call costs on a throwaway instance
                    tmp = make_controller(a, config, plant_params=None, period_s=ts)
                    y0 = 0.5 * (self.ax[a].sup.y_min + self.ax[a].sup.y_max)
                    tmp.reset(y0, 3.5e6, 3.5e6)
                    for _ in range(3):
                        tmp.step(y0, 3.5e6, 3.5e6, np.full(tmp.preview + 1, y0))
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        for a, c in built.items():
            self.ax[a].sup.install(c, int(round(ts * 1e9)))  # re-times the reference; reset at next sample

    def _on_set_parameters(self, params) -> SetParametersResult:
        flat = dict(self._flat)
        rate = self.rate_hz
        stale = self.stale_timeout_s
        tuning = False
        motion = {}
        for a, ax in self.ax.items():
            try:
                new, taken = group_update(MotionSettings, f"{a}.motion.", ax.motion, params)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if taken:
                motion[a] = new
        enable = None
        for prm in params:
            if prm.name.split(".")[0] in self.ax and ".motion." in prm.name:
                continue
            if prm.name == "motion_enabled":
                if not isinstance(prm.value, bool):
                    return SetParametersResult(successful=False,
                                               reason="motion_enabled must be true or false")
                enable = prm.value
            elif prm.name in self._flat:
                if prm.type_ == Parameter.Type.NOT_SET:
                    return SetParametersResult(successful=False, reason=f"{prm.name} cannot be undeclared")
                flat[prm.name] = prm.value
                tuning = True
            elif prm.name == "rate_hz":
                rate = prm.value
            elif prm.name == "stale_timeout_s":
                stale = prm.value
            elif self.has_parameter(prm.name) and self.get_parameter(prm.name).value == prm.value:
                continue  # a start-only parameter set to its value (ros2 param load of a dump): no change
            else:
                return SetParametersResult(successful=False,
                                           reason=f"{prm.name} cannot change at run time (restart the node)")
        for name, v in (("rate_hz", rate), ("stale_timeout_s", stale)):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                return SetParametersResult(successful=False, reason=f"{name} must be a finite number > 0, "
                                           f"got {v!r}")
        new_period_ns = int(round(1e9 / rate))
        if tuning or new_period_ns != self.period_ns:
            try:
                cfg = self._build_config(flat)
                # a set that leaves the configuration as it is (ros2 param load of a dump: every key
                # on its own) keeps the running controllers: a rebuild re-initialises them
                changed = new_period_ns != self.period_ns or not same_controllers(cfg, self.config)
                if changed:
                    self._install_controllers(cfg, self.axes, period_s=new_period_ns / 1e9)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.config = cfg
            self._flat = flat
            if changed:
                self.get_logger().info("parameters changed: controllers rebuilt, re-initialised from the "
                                       "next measurement")
        for a, m in motion.items():
            ax = self.ax[a]
            ax.motion = m
            ax.ref.set_limits(axis_limits(a, m), m)
        if enable is not None and enable != self.motion_enabled:
            self.motion_enabled = enable
            self.refs.set_enabled(enable, self._now_rel())
            self.get_logger().warning(f"motion {'enabled' if enable else 'disabled'}"
                                      + ("" if enable else ": trajectories refused, a move in progress "
                                         "stops"))
            for ax in self.ax.values():
                self._publish_status(ax, force=True)
        self.stale_timeout_s = float(stale)
        if new_period_ns != self.period_ns:
            self.period_ns = new_period_ns
            self.rate_hz = float(rate)
            if self._timer is not None:
                self._timer.cancel()
                self.destroy_timer(self._timer)
                self._timer = self.create_timer(self._tick_period_s(), self._tick, clock=self._steady)
        return SetParametersResult(successful=True)

    # --- endpoints --------------------------------------------------------------------------
    def _make_endpoints(self) -> None:
        if self.get_parameter("use_sim_time").value:
            # no ROS clock needed (see the module docstring): no /clock subscription
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
            self.get_logger().info("use_sim_time ignored: commands carry the stamps of the samples they "
                                   "answer; the node does not subscribe to /clock")
        self.pub_cmd, self.pub_ref, self.pub_est = {}, {}, {}
        # composed with the plant (SPEC 8.3): samples and commands also through the in-process link
        self._link = local_link.get()
        self._cmd_topic: dict[str, str] = {}
        self.msg_cmd, self.msg_ref, self.msg_est = {}, {}, {}
        wq = qos.writer_qos(qos.LOOP)  # deep writer history: samples lost on the way can still be repaired
        for a in self.axes:
            self.pub_cmd[a] = self.create_publisher(MESSAGE_TYPES["valve_current"], topics.valve_current(a),
                                                    wq)
            self.pub_ref[a] = self.create_publisher(MESSAGE_TYPES["reference"], topics.reference(a), wq)
            self.pub_est[a] = self.create_publisher(MESSAGE_TYPES["estimate"], topics.estimate(a), wq)
            self.msg_cmd[a] = cv.valve_current_msg(a, 0, 0.0)
            if self._link is not None:
                self._cmd_topic[a] = self.pub_cmd[a].topic_name
                self._link.advertise(self, self._cmd_topic[a])
            self.msg_ref[a] = cv.reference_msg(a, 0, 0.0, 0.0)
            self.msg_est[a] = cv.estimate_msg(0, [0.0] * 4)
        self.pub_diag = self.create_publisher(MESSAGE_TYPES["diagnostics"], topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        self.pub_status = {a: self.create_publisher(MESSAGE_TYPES["trajectory_status"],
                                                    topics.trajectory_status(a),
                                                    qos.STATUS) for a in self.axes}
        self.create_subscription(MESSAGE_TYPES["trajectory"], topics.TRAJECTORY, self._on_trajectory,
                                 qos.TRAJECTORY)
        self.create_service(SetBool, topics.ENABLE_SERVICE, self._on_enable)
        self._subscribed = False
        self._created_wall = time.monotonic()
        if self._ready_to_subscribe():
            self._make_subscriptions()

    def _outputs_matched(self) -> bool:
        pubs = [*self.pub_cmd.values(), *self.pub_ref.values(), *self.pub_est.values()]
        return all(local_link.matched_subscriptions(p) >= self.wait_subs for p in pubs)

    def _ready_to_subscribe(self) -> bool:
        """Subscribe to the samples: outputs matched (wait_for_subscribers) and, with await_trajectory, a
        trajectory for every axis received."""
        traj_ok = not self.await_trajectory or all(a in self._got_trajectory for a in self.axes)
        return traj_ok and (self.wait_subs <= 0 or self._outputs_matched())

    def _make_subscriptions(self) -> None:
        self._subscribed = True
        jt = MESSAGE_TYPES["sensor"]
        rq = copy(qos.LOOP)
        rq.depth = READER_DEPTH
        link = self._link
        for a in self.axes:
            if link is not None:  # the plant in this process hands its samples over directly
                link.subscribe(self, self.resolve_topic_name(topics.sensor(a)),
                               lambda m, a=a: self._on_sensor(a, m))
                link.subscribe(self, self.resolve_topic_name(topics.pressure(a)),
                               lambda m, a=a: self._on_pressure(a, m))
                continue
            self.create_subscription(jt, topics.sensor(a), lambda m, a=a: self._on_sensor(a, m), rq)
            self.create_subscription(MESSAGE_TYPES["pressure"], topics.pressure(a),
                                     lambda m, a=a: self._on_pressure(a, m), rq)
        # the plant announces its clock_mode, period_s and stamp origin there
        self.create_subscription(MESSAGE_TYPES["diagnostics"], topics.DIAGNOSTICS, self._on_diagnostics,
                                 qos.DIAGNOSTICS)

    # --- inputs ---------------------------------------------------------------------------
    def _on_sensor(self, a: str, msg) -> None:
        ax = self.ax[a]
        ns = cv.stamp_to_ns(msg.header.stamp)
        ax.s_ns, ax.y, ax.s_wall = ns, cv.sensor_value(msg), time.monotonic()
        self._arrived(ax, ns)
        if self._timer is not None and self.trigger == "timer":
            self._track_phase(ns)

    def _on_pressure(self, a: str, msg) -> None:
        ax = self.ax[a]
        ns = cv.stamp_to_ns(msg.header.stamp)
        ax.p_ns, (ax.p1, ax.p2), ax.p_wall = ns, cv.pressure_values(msg), time.monotonic()
        self._arrived(ax, ns)

    def _on_diagnostics(self, msg) -> None:
        for st in msg.status:
            if st.name != PLANT_STATUS:
                continue
            ann = PlantAnnouncement.from_values(cv.diagnostic_values(st))
            if ann.clock_mode is not None and not self._mode_agreed and not self.done:
                self._check_plant_mode(ann.clock_mode, ann.period_s)
            if self.clock_mode != "realtime":
                return
            origin = ann.stamp_origin_ns
            if origin is not None and origin > 0 and origin != self._plant_origin_ns:
                self._plant_origin_ns = origin
                if self._origin_ns is not None and origin != self._origin_ns:
                    moved = (origin - self._origin_ns) * 1e-9
                    self.get_logger().warning(f"plant stamp origin moved by {moved:+.3f} s: "
                                              "reference time follows the plant's t_k")
                self._origin_ns = origin
            return

    def _check_plant_mode(self, mode: str, period: float | None) -> None:
        """The plant's announcement: agree, or refuse (exit 2) when its clock_mode or period is not
        this node's; a command computed against another time base would be wrong at the valve. A
        period the plant does not announce (or garbles) counts as this node's."""
        self._plant_mode = mode
        fix = ""
        if mode != self.clock_mode:
            fix = (f"plant_node runs clock_mode={mode}, this controller clock_mode={self.clock_mode}: "
                   f"restart the controller with -p clock_mode:={mode}")
        else:
            plant_ns = int(round(period * 1e9)) if period is not None else self.period_ns
            if plant_ns != self.period_ns:
                fix = (f"plant_node runs period_s={period:g} s, this controller "
                       f"rate_hz={self.rate_hz:g} (period {self.period_ns * 1e-9:g} s): restart the "
                       f"controller with -p rate_hz:={1e9 / plant_ns:g}")
        if not fix:
            self._mode_agreed = True
            self.get_logger().info(f"plant_node announced clock_mode={mode}: agrees with this controller")
            if self.clock_mode == "lockstep":  # sample sets held back until now
                for ax in self.ax.values():
                    if ax.s_ns == ax.p_ns == ax.pending_ns > ax.answered_ns:
                        self._control(ax, ax.pending_ns, ax.y, ax.p1, ax.p2)
            return
        self.get_logger().error(f"refusing to control: {fix}. No command was or will be sent (the plant's "
                                "watchdog / lockstep timeout keeps the valves centred); exiting with code 2")
        for ax in self.ax.values():
            ax.sup.set_fault(InputFault.MODE_MISMATCH)
        self._publish_diagnostics(0)
        self.exit_code = 2
        self.done = True

    def _plant_agrees(self) -> bool:
        """True once commands may go out: the plant announced this node's clock_mode and period, or
        announced nothing within PLANT_MODE_WAIT_S of the first sample (then with a warning)."""
        if self.done:
            return False
        if self._mode_agreed or self._mode_assumed:
            return True
        now = time.monotonic()
        if self._mode_wait_since is None:
            self._mode_wait_since = now
            return False
        if now - self._mode_wait_since < PLANT_MODE_WAIT_S:
            return False
        self._mode_assumed = True  # a later announcement is still checked (_on_diagnostics)
        self.get_logger().warning(f"no clock_mode announcement from plant_node within {PLANT_MODE_WAIT_S} s "
                                  f"of the first sample: going on in clock_mode={self.clock_mode}")
        return True

    def _arrived(self, ax: _Axis, ns: int) -> None:
        if self._origin_ns is None:
            now = time.monotonic()
            if self._first_sample is None:
                self._first_sample = (ns, now)
            elif now - self._first_sample[1] > ORIGIN_WAIT_S:
                self._origin_ns = self._first_sample[0]
                self.get_logger().warning(f"no stamp_origin_ns from the plant within {ORIGIN_WAIT_S} s: "
                                          "reference time counted from the first sample")
        if ns > ax.pending_ns:
            ax.pending_ns, ax.pending_wall = ns, time.monotonic()
        if self.clock_mode == "lockstep" and ax.s_ns == ax.p_ns == ns and ns > ax.answered_ns:
            self._control(ax, ns, ax.y, ax.p1, ax.p2)
        elif self.trigger == "arrival" and self.clock_mode == "realtime":
            if ax.s_ns == ax.p_ns == ns and ns > ax.answered_ns and self._origin_ns is not None:
                self._answer(ax)  # bad input is judged (0 A) and good input after it recovers, in _control
        elif ax.waiting and ax.s_ns == ax.p_ns == ns and ns > ax.answered_ns and ax.sup.fault is None:
            ax.waiting = False  # real time: the tick found nothing new; this sample is answered now
            ax.sup.counters.late_answers += 1
            self._answer(ax)

    # --- control --------------------------------------------------------------------------
    # --- targets ----------------------------------------------------------------------------
    def _now_rel(self) -> int | None:
        """Reference time of the newest sample answered (ns from the stamp origin), None before any."""
        done = [ax.answered_ns for ax in self.ax.values() if ax.answered_ns >= 0]
        if not done or self._origin_ns is None:
            return None
        return max(done) - self._origin_ns

    def _on_trajectory(self, msg) -> None:
        """A JointTrajectory from the graph: checked now, spliced in at the next control step (SPEC 4.6)."""
        try:
            stamp_ns, joints, pts = cv.trajectory_values(msg)
            if not joints:
                raise ValueError("no joint_names")
            if len(set(joints)) != len(joints):
                raise ValueError(f"duplicate joint names {list(joints)}")
        except ValueError as exc:
            self.refs.refuse(tuple(self.axes), f"malformed trajectory: {exc}")
            self._report(self.refs.take_refusals())
            return
        if stamp_ns != 0 and self._origin_ns is None:
            self._early_trajectories.append(msg)   # real time: the stamp means nothing before the origin
            self._got_trajectory.update(j for j in joints if j in self.ax)
            if not self._subscribed and self._ready_to_subscribe():
                self._make_subscriptions()
            return
        key = (stamp_ns, joints, tuple(pts))
        if key == self._last_trajectory:
            # the same message again (the scenario player re-sends to new subscribers): no new command
            return
        self._last_trajectory = key
        start = None if stamp_ns == 0 else stamp_ns - self._origin_ns
        trajs = {}
        for i, j in enumerate(joints):
            trajs[j] = AxisTrajectory(j, start, tuple(
                TrajectoryPoint(t, p[i], v[i] if v is not None else None, acc[i] if acc is not None else None)
                for t, p, v, acc in pts))
        why = self.refs.submit(trajs)
        if not why:
            self._got_trajectory.update(j for j in joints if j in self.ax)
            if not self._subscribed and self._ready_to_subscribe():
                self._make_subscriptions()
        self._report(self.refs.take_refusals())
        for j in joints:
            if j in self.ax:
                self._publish_status(self.ax[j])

    def _report(self, refusals) -> None:
        for axes, why in refusals:
            self.get_logger().warning(f"trajectory refused, nothing of it applied: {why}")
            for a in axes:
                if a in self.ax:
                    self.ax[a].refusal_latest = True
                    self._publish_status(self.ax[a], force=True)
        if refusals:
            self._publish_diagnostics(max((ax.answered_ns for ax in self.ax.values()), default=0))

    def _on_enable(self, request, response):
        """~/enable (std_srvs/SetBool): the parameter motion_enabled, through the parameter callback."""
        res = self.set_parameters([Parameter("motion_enabled", value=bool(request.data))])[0]
        response.success = bool(res.successful)
        response.message = (("motion enabled" if request.data else "motion disabled: trajectories refused, a "
                             "move in progress stops within the limits") if res.successful else res.reason)
        return response

    def _publish_status(self, ax: _Axis, force: bool = False) -> None:
        """The axis's trajectory status (latched topic) when it changed, or with ``force``."""
        t_rel = self._now_rel()
        st = ax.ref.status(t_rel if t_rel is not None else 0) if ax.ref is not None else None
        if st is None:
            return
        key = (st.activity, st.in_position, st.accepted, st.refused, st.motion_enabled)
        if key == ax.status_key and not force:
            return
        if st.accepted and key[2] != (ax.status_key[2] if ax.status_key else 0):
            ax.refusal_latest = False
        ax.status_key = key
        if ax.refusal_latest:
            level, text = "ERROR", f"refused: {st.last_refusal}"
        elif not st.motion_enabled:
            level, text = "WARN", "motion disabled" + (", stopping" if st.activity is Activity.STOPPING
                                                       else "")
        elif st.in_position:
            level, text = "OK", "in position"
        elif st.activity is Activity.MOVING:
            level, text = "WARN", f"moving, {st.time_left_s:.3f} s left"
        else:
            level, text = "WARN", st.activity.value + ("" if st.activity is Activity.WAITING
                                                       else ", not in position")
        ns = (t_rel or 0) + (self._origin_ns or 0)
        self.pub_status[ax.name].publish(cv.diagnostic_array(max(ns, 0), [cv.diagnostic_status(
            trajectory_status(ax.name), f"drillarm/{ax.name}", level, text,
            self._status_values(st))]))

    @staticmethod
    def _status_values(st) -> dict:
        return {"activity": st.activity.value, "time_left_s": float(st.time_left_s),
                "in_position": st.in_position,
                "target": float(st.target), "error": float(st.error), "motion_enabled": st.motion_enabled,
                "accepted": st.accepted, "refused": st.refused, "last_refusal": st.last_refusal}

    def _control(self, ax: _Axis, ns: int, y: float, p1: float, p2: float,
                 stale: InputFault | None = None, detail: str = "") -> None:
        """Compute and publish the command answering the sample stamped ``ns``.

        ``stale``: None or the kind of stale input (``InputFault.STALE_SENSOR``/``STALE_PRESSURE``,
        ``detail`` for the log); then 0 A. The step itself is ``AxisSupervisor.step``; here: the
        plant's mode (nothing goes out before it is known to agree, ``_plant_agrees``), the time base,
        logging and publishing (SPEC 8).
        """
        if not self._plant_agrees():
            return
        ax.answered_ns = max(ax.answered_ns, ns)
        t_ref = ns - (self._origin_ns or 0)
        sup = ax.sup
        if self.clock_mode == "lockstep" and t_ref % self.period_ns:
            sup.counters.off_grid_samples += 1  # the plant's period is not 1/rate_hz: not the offline loop
            if sup.counters.off_grid_samples == 1:
                self.get_logger().warning(f"{ax.name}: sample stamp {ns} ns is not a multiple of the "
                                          f"control period {self.period_ns} ns: the plant's clock_mode or "
                                          "period is not this node's (set clock_mode and rate_hz = "
                                          "1/period_s of the plant)")
        if self._early_trajectories and stale is None and sup.judge(y, p1, p2)[0] is None:
            early, self._early_trajectories = self._early_trajectories, []
            for m in early:   # real time: now that the stamp origin is known (before begin_step)
                self._on_trajectory(m)
        res = sup.step(t_ref, y, p1, p2, stale, detail, lambda ev: self._on_step_event(ax, ns, ev))
        self._publish(ax, ns, res.u, res.ref, res.velocity)
        self._publish_status(ax)
        self.step_count += 1
        if self.clock_mode == "lockstep" and self.step_count % DIAG_EVERY_STEPS == 0:
            self._publish_diagnostics(ns)

    def _on_step_event(self, ax: _Axis, ns: int, ev: Event) -> None:
        """Log (and report) an event of ``AxisSupervisor.step`` when it happens, so /diagnostics
        published for it shows the counters of that moment."""
        kind = ev.kind
        if kind is EventKind.REFUSALS:
            self._report(ev.refusals)
        elif kind is EventKind.CLIPPED_FIRST_TIME:
            self.get_logger().warning(f"{ax.name}: reference outside the axis limits [{ax.sup.y_min}, "
                                      f"{ax.sup.y_max}] clipped (counted in diagnostics)")
        elif kind is EventKind.ENTERED_BAD:
            self.get_logger().error(f"{ax.name}: {ev.fault.value} ({ev.detail}): valve command 0 A until "
                                    "the data is good")
            self._publish_diagnostics(ns)
        elif kind is EventKind.RECOVERED:
            self.get_logger().info(f"{ax.name}: data good again, controller re-initialised from the "
                                   "measurement, control resumed")
            self._publish_diagnostics(ns)

    def _publish(self, ax: _Axis, ns: int, u: float, ref: np.ndarray | None, vel: float | None) -> None:
        a = ax.name
        if not ax.matched:  # the first command must not be lost to discovery
            end = time.monotonic() + MATCH_WAIT_S
            while local_link.matched_subscriptions(self.pub_cmd[a]) < 1 and time.monotonic() < end:
                time.sleep(0.002)
            ax.matched = True
        sec, nsec = divmod(ns, cv.NS_PER_S)
        m = self.msg_cmd[a]
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        m.effort[0] = u
        link = self._link
        if link is not None:  # the plant in this process first (SPEC 8.3)
            link.publish(self, self._cmd_topic[a], m)
        r = e = None
        if ref is not None:   # (none before the first good sample: no reference yet)
            r = self.msg_ref[a]
            r.header.stamp.sec, r.header.stamp.nanosec = sec, nsec
            r.position[0] = float(ref[0])
            r.velocity[0] = vel
        d = ax.sup.last_diag
        z = d.z if d is not None and d.has_z and ax.sup.fault is None else None
        if z is not None and len(z) == 4:
            e = self.msg_est[a]
            e.header.stamp.sec, e.header.stamp.nanosec = sec, nsec
            ep = e.position
            ep[0], ep[1], ep[2], ep[3] = z
        if link is None:
            self._publish_copies(a, m, r, e)
        else:  # after the plant's other axes got their samples (local_link, batches)
            link.defer(self, lambda: self._publish_copies(a, m, r, e))

    def _publish_copies(self, a: str, m, r, e) -> None:
        """The DDS publishes of one period of ``a``: the command, the reference and the estimate
        (None: not this period)."""
        self.pub_cmd[a].publish(m)
        if r is not None:
            self.pub_ref[a].publish(r)
        if e is not None:
            self.pub_est[a].publish(e)

    def _tick(self) -> None:
        """Real time: a control step for each axis with a new sample (see the module docstring)."""
        if self._origin_ns is None or not self._plant_agrees():
            return  # reference time unknown yet: no command (the plant's watchdog keeps the valve centred)
        now = time.monotonic()
        for ax in self.ax.values():
            ax.waiting = False
            if ax.s_ns < 0 or ax.p_ns < 0:
                continue  # nothing to answer yet
            age_s, age_p = now - ax.s_wall, now - ax.p_wall
            if age_s > self.stale_timeout_s or age_p > self.stale_timeout_s:
                stale = InputFault.STALE_SENSOR if age_s > self.stale_timeout_s else InputFault.STALE_PRESSURE
                # 0 A every tick (stamped with the last sample; no new answer) until fresh samples come
                self._control(ax, max(ax.s_ns, 0), ax.y, ax.p1, ax.p2, stale,
                              f"no sample for {max(age_s, age_p):.3f} s")
                continue
            if ax.s_ns <= ax.answered_ns:
                ax.sup.counters.no_new_sample_ticks += 1  # nothing new: the plant holds the last command
                ax.waiting = True  # answer the sample when it arrives (_arrived)
                continue
            if self.trigger == "arrival" and now - ax.s_wall < 0.5 / self.rate_hz:
                continue  # its pressure sample is on the way: answered on arrival
            self._answer(ax)  # (arrival: its pressure sample was lost; answered with the latest one)

    def _tick_period_s(self) -> float:
        """Real time: the timer period, s (arrival trigger: only stale and incomplete input to catch)."""
        period = 1.0 / self.rate_hz
        return period if self.trigger == "timer" else max(period, STALE_CHECK_PERIOD_S)

    def _answer(self, ax: _Axis) -> None:
        """Real time: the command for the newest sample of ``ax``, with the timing statistics."""
        c = ax.sup.counters
        if ax.answered_ns >= 0 and ax.sup.fault is None:
            gap = (ax.s_ns - ax.answered_ns) // self.period_ns - 1
            if gap > 0:
                c.skipped_samples += gap
                c.deadline_misses += gap
        arrival = ax.s_wall
        self._control(ax, ax.s_ns, ax.y, ax.p1, ax.p2)
        resp = time.monotonic() - arrival
        c.response.add(resp)
        if resp * self.rate_hz > 1.0:
            c.deadline_misses += 1

    def _track_phase(self, ns: int) -> None:
        """Real time: mean arrival delay of the samples; (re-)align the timer phase to it."""
        d = (time.time_ns() - ns) * 1e-9  # receipt - stamp: both on the system clock of this host
        self._arrivals += 1
        avg = self._delay_avg_s
        self._delay_avg_s = d if avg is None else avg + 0.01 * (d - avg)
        if self._arrivals < ALIGN_AFTER_SAMPLES or self._align_timer is not None or self._origin_ns is None:
            return
        now = time.monotonic()
        if now < self._next_align:
            return
        # the next tick at (stamp + mean delay + margin): this sample came d after its stamp
        wait = self._delay_avg_s + ALIGN_MARGIN / self.rate_hz - d
        if wait <= 0.0:
            return  # a late arrival: align on another one
        self._next_align = now + REALIGN_PERIOD_S
        self._align_timer = self.create_timer(wait, self._align, clock=self._steady)

    def _align(self) -> None:
        t = self._align_timer
        if t is not None:
            t.cancel()
            self.destroy_timer(t)
        self._align_timer = None
        if self._timer is not None:
            self._timer.reset()
        self._tick()

    def _supervise(self) -> None:
        now = time.monotonic()
        if not self._subscribed:
            if self._ready_to_subscribe():
                self._make_subscriptions()
            elif now - self._created_wall > READY_WAIT_S and (not self.await_trajectory
                                                              or self._got_trajectory >= set(self.axes)):
                self.get_logger().warning(f"outputs not matched by {self.wait_subs} subscriber(s) each "
                                          f"within {READY_WAIT_S:g} s: subscribing to the samples anyway")
                self._make_subscriptions()
        if self.clock_mode == "lockstep":
            for ax in self.ax.values():
                if (ax.s_ns == ax.p_ns == ax.pending_ns > ax.answered_ns
                        and not (self._mode_agreed or self._mode_assumed)):
                    self._control(ax, ax.pending_ns, ax.y, ax.p1, ax.p2)  # held back for the plant's mode
                elif ax.pending_ns > ax.answered_ns and now - ax.pending_wall > self.stale_timeout_s:
                    which = InputFault.STALE_SENSOR if ax.s_ns < ax.pending_ns else InputFault.STALE_PRESSURE
                    self._control(ax, ax.pending_ns, ax.y, ax.p1, ax.p2, which,
                                  f"incomplete sample set for {now - ax.pending_wall:.3f} s")
        if now - self._last_diag_wall >= (DIAG_WALL_PERIOD_S if self.clock_mode == "realtime" else 1.0):
            self._publish_diagnostics(max((ax.answered_ns for ax in self.ax.values()), default=0))

    # --- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self, ns: int) -> None:
        self._last_diag_wall = time.monotonic()
        if self.clock_mode == "realtime":
            ns = self.get_clock().now().nanoseconds
        statuses = []
        realtime = self.clock_mode == "realtime"
        for ax in self.ax.values():
            level, msg = ax.sup.diagnostic_level()
            traj = self._status_values(ax.ref.status(self._now_rel() or 0))
            statuses.append(cv.diagnostic_status(
                controller_status(ax.name), f"drillarm/{ax.name}", level, msg,
                ax.sup.diagnostic_values(self.config.name, self.kind, traj, realtime)))
        self.pub_diag.publish(cv.diagnostic_array(max(ns, 0), statuses))
        # lockstep: on change only, so the bag of a run is the same every time
        if self.clock_mode == "realtime":
            for ax in self.ax.values():
                self._publish_status(ax, force=True)


def component(cli_args: list[str] | None = None) -> NodeSpec:
    """controller_node as one node of a process (``run_nodes``); ``cli_args``: its own ``--ros-args`` when
    it shares the process with other nodes (composition), None for the process-wide ones."""
    return NodeSpec("controller_node", ControllerNode, cli_args)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run``: spin ControllerNode until its run ends or SIGINT/SIGTERM."""
    return run_nodes([component()], args)


if __name__ == "__main__":
    sys.exit(main())
