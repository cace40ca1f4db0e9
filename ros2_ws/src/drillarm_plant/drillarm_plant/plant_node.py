"""plant_node: the ROS 2 adapter of :class:`drillarm_plant.plant.Plant` (SPEC 8).

``ros2 run drillarm_plant plant_node --ros-args -p scenario:=step_slew -p clock_mode:=lockstep``

Topics (names, types, QoS and conversions from drillarm_msgs_py), per axis of the scenario:
publishes ``/drillarm/<axis>/sensor``, ``.../pressure``, ``.../ground_truth``; subscribes
``/drillarm/<axis>/valve_current``; publishes ``/clock`` (lockstep) and ``/diagnostics``.

Clock protocols (docs/SPEC.md; the what, not the why, is summarised here):

- lockstep (``clock_mode: lockstep``, SPEC 8.2): sample k (``/clock`` = t_k, then per axis sensor,
  pressure and ground truth, all stamped t_k) goes out once the commands stamped t_(k-1) have come
  on every axis; the plant then steps one period with them (ZOH). Without a complete answer
  within ``lockstep_timeout_s`` (wall) the controller is lost: valves centred, free run at
  real-time pace until a complete answer to the current sample resumes lockstep. At the end
  (``duration_s``, the same period count as drillarm_sim.simulate) it exits 0 with
  ``exit_at_end``, else stays with sim time paused and republishes its diagnostics;
- realtime (``clock_mode: realtime``, SPEC 9.1): ticked at each ``period_s`` deadline by the
  process's spin loop (``loop_deadline``/``loop_tick``, node_support.run_nodes), the latest
  command held, a late tick caught up (every missed period integrated, only the newest sample
  sent, a lag beyond ``MAX_LAG_S`` given up as ``overruns``); a command is valid for
  ``watchdog_timeout_s`` after the stamp of the sample it answers: one already older on arrival is
  refused (``stale_commands``), and the watchdog centres a valve whose newest command is older
  (:mod:`drillarm_plant.command_gate`, SPEC 9.1); it exits at the end of the scenario;
- both announce ``clock_mode``, ``period_s`` and ``stamp_origin_ns`` on /diagnostics before the
  first sample (SPEC 8, mode agreement); after a centring the valve re-engages at most
  ``REENGAGE_DU_A`` per period (soft start, :mod:`drillarm_plant.soft_start`, SPEC 8.2).

Fault injection (off by default, for the fault tests; a WARN line at start when on):
``fault.sensor_silence.axis`` (``''`` = off), ``fault.sensor_silence.start_s`` and
``fault.sensor_silence.duration_s``: the position-sensor topic of that axis publishes
nothing for plant times t_k in [start, start + duration) (pressure and ground truth go on),
counted as ``silenced_samples`` in the axis' diagnostics.

Ground truth stamped t_k holds the true state at t_k and the current applied over the
period that ended at t_k, [t_(k-1), t_k] (``Plant.truth()``).

Diagnostics (``/diagnostics``, every 100 periods in lockstep/free run, 10 Hz in real time):
one status per axis (``plant_node/<axis>``: commands, rejected_nonfinite, clamped,
late_commands, stale_commands, watchdog_trips, applied_current_A, silenced_samples and, in real
time, ``command_latency_*``: receipt of an accepted command minus its sample's due time) and one
for the node (mode, periods, sim_time_s, wall_s, waiting_time_s: wall time spent waiting for
commands, controller_losses, overruns, skipped_samples, stamp_origin_ns and, in real time,
``publish_lateness_*`` (p50/p99/max/mean, s), ``late_samples``, ``tick_interval_*`` and
``wake_lateness_*``: a tick's start after its deadline).

Composed with controller_node (``compose``, SPEC 8.3) the samples and commands also go through the
in-process link (``drillarm_msgs_py.local_link``); in lockstep the plant then advances from a pump
timer (``_pump``) instead of inside the command's callback.

Parameters are declared with descriptors (units, ranges). Invalid values are refused at
start (fatal log line with the reason, exit code 2) and at run time (set refused with the
reason, old value kept). Only the timeouts and ``exit_at_end`` can change at run time.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import replace

from drillarm_msgs_py import conversions as cv
from drillarm_msgs_py import local_link, qos, topics
from drillarm_msgs_py.diagnostics import PLANT_STATUS, PlantAnnouncement, plant_axis_status
from drillarm_msgs_py.node_support import (
    NodeSpec,
    ParameterError,
    add_number_coercion,
    declare_group,
    declare_realtime,
    group_update,
    run_nodes,
    wait_for_acks,
)
from drillarm_msgs_py.timing import DelayStats
from drillarm_msgs_py.types import GROUND_TRUTH_FIELDS, MESSAGE_TYPES
from rcl_interfaces.msg import (
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from .command_gate import CommandGate, Verdict
from .node_settings import PlantOverrides, PlantRunSettings, SensorSilenceFault
from .pacing import WallPacer
from .plant import Plant
from .scenario_player import resend_messages, trajectory_messages
from .scenarios import load_scenario
from .sensors import SensorParams
from .soft_start import SoftStart

DIAG_EVERY_PERIODS = 100
"""Diagnostics period in lockstep and free run, control periods."""
DIAG_WALL_PERIOD_S = 0.1
"""Diagnostics period in real time, s (10 Hz)."""
ENDED_DIAG_PERIOD_S = 1.0
"""After the end of a lockstep run without exit_at_end: diagnostics ("ended") this often, s."""
SUPERVISE_PERIOD_S = 0.02
"""Wall-clock supervision timer (start conditions, lockstep timeout, real-time diagnostics), s."""
START_POLL_S = 0.001
"""Real time, before the start: how often the spin loop returns to see the run start, s."""
PUMP_PERIOD_S = 0.001
"""Lockstep composed with the controller (SPEC 8.3): period of the pump timer that advances the run, s."""
PUMP_BUDGET_S = 0.002
"""Longest wall time one pump tick runs periods back to back before it gives the executor back, s."""
MAX_LAG_S = 0.25
"""Real time / free run: a tick later than this (wall, s) gives the lag up instead of catching up."""
ACK_WAIT_S = 5.0
"""At the end with exit_at_end: total wall time to wait for subscribers' acknowledgements, s."""


class _AxisStats:
    __slots__ = ("commands", "rejected", "clamped", "late", "stale", "trips", "tripped", "silenced")

    def __init__(self):
        self.commands = self.rejected = self.clamped = self.late = self.stale = self.trips = self.silenced = 0
        self.tripped = False


class PlantNode(Node):
    """See the module docstring."""

    def __init__(self, **kw):
        super().__init__("plant_node", **kw)
        self._declare_and_build()
        add_number_coercion(self)   # an int or '1e-07' for a double parameter (ros2 param set / load)
        self.done = False
        self.exit_code = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        p = self.plant
        self.axes = p.axes
        self.u_max = p.params.valve.u_max
        self.period_ns = p.period_ns
        self.n_end = int(round(self.duration_s / p.period_s))
        self.stats = {a: _AxisStats() for a in self.axes}
        # per axis: the held valid current, the command age rule and the watchdog (SPEC 9.1)
        self._gate = {a: CommandGate(self.u_max, self.watchdog_timeout_s, MAX_LAG_S, p.period_s)
                      for a in self.axes}
        self._answered: dict[str, bool] = dict.fromkeys(self.axes, False)
        self._pacer = WallPacer(p.period_s, MAX_LAG_S)   # real time / free run deadlines (SPEC 9.1)
        self._soft = {a: SoftStart() for a in self.axes}   # re-engagement after a centring (SPEC 8.2)
        self.mode = "waiting"
        self.t_pub = -1                  # stamp (sim ns) of the last published sample
        self._sample_wall = 0.0          # monotonic time the last sample went out
        self.waiting_s = 0.0
        self.losses = 0
        self.overruns = 0
        self.skipped = 0
        self.lateness = DelayStats()      # real time: sample publication after its due time, s
        self.tick_gap = DelayStats()      # real time: wall time between timer ticks, s
        self.wake = DelayStats()          # real time: start of a tick after the deadline it serves, s
        # real time: per axis, receipt of an accepted command minus the due time of the sample it
        # answers (stamp -> receipt at the plant, SPEC 9.1), s
        self.cmd_latency = {a: DelayStats() for a in self.axes}
        self._last_tick_wall = 0.0
        self.start_wall = 0.0
        self.t0_wall_ns = 0
        self._paced = False              # real time / free run: the spin loop calls loop_tick at deadlines
        self._pump_timer = None
        self._ready_since: float | None = None
        self._last_diag_wall = 0.0
        self._make_endpoints()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(SUPERVISE_PERIOD_S, self._supervise, clock=self._steady)
        self.get_logger().info(
            f"scenario {p.scenario.name} ({', '.join(self.axes)}), {self.clock_mode}, period "
            f"{p.period_s * 1e3:g} ms, {self.n_end} periods; waiting for {self.wait_subs} subscriber(s) per "
            f"sample topic and {self.wait_pubs} publisher(s) per command topic")

    # --- parameters -----------------------------------------------------------------------
    def _declare_and_build(self) -> None:
        run = declare_group(self, "", PlantRunSettings)
        self.run = run
        try:
            sc = load_scenario(run.scenario)
        except ValueError as exc:
            raise ParameterError(f"parameter scenario: {exc}") from None
        self.clock_mode = run.clock_mode
        self.realtime_settings = declare_realtime(self, self.clock_mode == "realtime")
        period_s, dur, seed = run.period_s, run.duration_s, run.seed
        self.lockstep_timeout_s = run.lockstep_timeout_s
        self.watchdog_timeout_s = run.watchdog_timeout_s
        self.wait_subs = run.wait_for_subscribers
        self.wait_pubs = run.wait_for_publishers
        self.wait_truth = run.wait_for_truth_subscribers
        self.start_delay_s = run.start_delay_s
        self.exit_at_end = run.exit_at_end
        self.play_reference = run.play_reference
        fault = declare_group(self, "fault.sensor_silence.", SensorSilenceFault)
        if fault.axis and fault.axis not in sc.axes:
            raise ParameterError(f"parameter fault.sensor_silence.axis must be one of {('', *sc.axes)} "
                                 f"(the scenario's axes), got {fault.axis!r}")
        self.silence_axis, self.silence_start_s = fault.axis, fault.start_s
        self.silence_dur_s = fault.duration_s
        # sensors: defaults are the scenario's settings
        sensor_params = declare_group(self, "sensors.", SensorParams, defaults=sc.sensor_params())
        # plant: the scenario's off-nominal scale factors, and a few physical values
        scenario_scales = {k: float(sc.plant.get(k, 1.0)) for k in PlantOverrides.SCALES}
        over = declare_group(self, "plant.", PlantOverrides,
                             defaults=replace(PlantOverrides(), **scenario_scales))
        try:
            params = over.params()
            scales = {k: getattr(over, k) for k in PlantOverrides.SCALES}
            plant_scales = {k: v for k, v in scales.items() if k in sc.plant or v != 1.0}
            sc = replace(sc, plant=plant_scales)
            self.plant = Plant(params, sc, sensor_params=sensor_params, seed=seed, period_s=period_s)
            # first-call costs (numba kernels, ~0.2 s) on a throwaway copy, not inside the run
            Plant(params, sc, sensor_params=sensor_params, seed=seed, period_s=period_s).step(
                dict.fromkeys(self.plant.axes, 0.0))
        except (ValueError, TypeError) as exc:
            raise ParameterError(str(exc)) from None
        self.duration_s = dur if dur > 0 else sc.duration_s
        self._progress_every = max(1, int(round(1.0 / self.plant.period_s)))
        pn = self.plant.period_ns
        if self.silence_axis and self.silence_dur_s > 0:
            # integer ns window [start, end) on the sample grid
            self._silence = (self.silence_axis, int(round(self.silence_start_s * 1e9)),
                             int(round((self.silence_start_s + self.silence_dur_s) * 1e9)))
            self.get_logger().warning(
                f"FAULT INJECTION on: {self.silence_axis} position sensor silent for t in "
                f"[{self.silence_start_s:g}, {self.silence_start_s + self.silence_dur_s:g}) s "
                f"({-(-(self._silence[2] - self._silence[1]) // pn)} samples)")
        else:
            self._silence = None

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run-time sets of the PlantRunSettings fields that are not read-only (rclpy refuses the
        read-only ones itself), validated by the schema; the old values stay on a refusal."""
        try:
            run, taken = group_update(PlantRunSettings, "", self.run, params)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        other = [p.name for p in params if p.name not in taken]
        if other:  # e.g. use_sim_time: the plant's clocks are fixed by its clock_mode
            return SetParametersResult(successful=False,
                                       reason=f"{other[0]} cannot change at run time (restart the node)")
        self.run = run
        self.lockstep_timeout_s = run.lockstep_timeout_s
        self.watchdog_timeout_s = run.watchdog_timeout_s
        self.exit_at_end = run.exit_at_end
        for g in self._gate.values():
            g.timeout_s = self.watchdog_timeout_s
        return SetParametersResult(successful=True)

    # --- endpoints --------------------------------------------------------------------------
    def _make_endpoints(self) -> None:
        jt = MESSAGE_TYPES["sensor"]
        loop = qos.writer_qos(qos.LOOP)  # deep writer history: lost samples can still be repaired
        self.pub_sensor, self.pub_pressure, self.pub_truth = {}, {}, {}
        self.msg_sensor, self.msg_pressure, self.msg_truth = {}, {}, {}
        self.sub_cmd = {}
        # composed with the controller (SPEC 8.3): the loop's samples and commands also go through the
        # in-process link; the commands come only from it (no DDS subscription of its own)
        self._link = local_link.get()
        self._link_topic: dict[tuple[str, str], str] = {}
        zero_truth = dict.fromkeys(GROUND_TRUTH_FIELDS, 0.0)
        for a in self.axes:
            self.pub_sensor[a] = self.create_publisher(jt, topics.sensor(a), loop)
            self.pub_pressure[a] = self.create_publisher(MESSAGE_TYPES["pressure"], topics.pressure(a), loop)
            self.pub_truth[a] = self.create_publisher(MESSAGE_TYPES["ground_truth"], topics.ground_truth(a),
                                                      loop)
            # preallocated messages, updated in place (publish serialises synchronously)
            self.msg_sensor[a] = cv.sensor_msg(a, 0, 0.0)
            self.msg_pressure[a] = cv.pressure_msg(0, 0.0, 0.0)
            self.msg_truth[a] = cv.ground_truth_msg(0, zero_truth)
            vc = topics.valve_current(a)
            if self._link is None:
                self.sub_cmd[a] = self.create_subscription(MESSAGE_TYPES["valve_current"], vc,
                                                           lambda m, a=a: self._on_command(a, m), qos.LOOP)
            else:
                for kind, pub in (("sensor", self.pub_sensor[a]), ("pressure", self.pub_pressure[a])):
                    self._link_topic[(a, kind)] = pub.topic_name
                    self._link.advertise(self, pub.topic_name)
                vc = self.resolve_topic_name(vc)
                self._link_topic[(a, "valve_current")] = vc
                self._link.subscribe(self, vc, lambda m, a=a: self._on_command(a, m))
        self.pub_clock = (self.create_publisher(MESSAGE_TYPES["clock"], topics.CLOCK,
                                                qos.writer_qos(qos.CLOCK))
                          if self.clock_mode == "lockstep" else None)
        self.msg_clock = cv.clock_msg(0)
        self.pub_diag = self.create_publisher(MESSAGE_TYPES["diagnostics"], topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        self.pub_traj = (self.create_publisher(MESSAGE_TYPES["trajectory"], topics.TRAJECTORY, qos.TRAJECTORY)
                         if self.play_reference else None)
        self._traj_subs = 0

    def _graph_ready(self) -> bool:
        link = self._link
        for a in self.axes:
            if local_link.matched_subscriptions(self.pub_sensor[a]) < self.wait_subs:
                return False
            if self.pub_truth[a].get_subscription_count() < self.wait_truth:
                return False
        if self.wait_pubs > 0:
            for a in self.axes:
                n = (self.sub_cmd[a].get_publisher_count() if link is None
                     else link.publisher_count(self._link_topic[(a, "valve_current")]))
                if n < self.wait_pubs:
                    return False
        return True

    # --- samples ------------------------------------------------------------------------------
    def _stamp_ns(self) -> int:
        t = self.plant.t_ns
        return t if self.clock_mode == "lockstep" else self.t0_wall_ns + t

    def _publish_sample(self, sensors: bool = True) -> None:
        """Ground truth (and /clock) of t_k; with ``sensors`` also the sensor and pressure samples.
        The sample is current before it goes out: composed with the controller, its answer comes
        back inside this call (SPEC 8.3)."""
        p = self.plant
        ns = self._stamp_ns()
        self.t_pub = p.t_ns
        self._sample_wall = time.monotonic()
        for a in self.axes:
            self._answered[a] = False
        sec, nsec = divmod(ns, cv.NS_PER_S)
        if self.pub_clock is not None:
            c = self.msg_clock.clock
            c.sec, c.nanosec = sec, nsec
            self.pub_clock.publish(self.msg_clock)
        meas = p.measure()  # every period, published or not: the sensor model's stream stays the same
        truth = p.truth()
        sil = self._silence
        silent = {a: sil is not None and a == sil[0] and sil[1] <= p.t_ns < sil[2] for a in self.axes}
        link = self._link
        if link is None:
            self._publish_axes(meas, truth, silent, sensors, sec, nsec)
            return
        # composed with the controller: every axis's samples in-process first, so the second axis's
        # command does not wait for the first one's DDS publishes; then all of them over DDS (SPEC 8.3)
        with link.batch():
            if sensors:
                for a in self.axes:
                    s, pr = self._fill_samples(a, meas[a], sec, nsec)
                    if not silent[a]:
                        link.publish(self, self._link_topic[(a, "sensor")], s)
                    link.publish(self, self._link_topic[(a, "pressure")], pr)
        self._publish_axes(meas, truth, silent, sensors, sec, nsec, filled=True)

    def _fill_samples(self, a: str, m, sec: int, nsec: int):
        """The sensor and pressure messages of ``a`` for the stamp (sec, nsec), filled in place."""
        s = self.msg_sensor[a]
        s.header.stamp.sec, s.header.stamp.nanosec = sec, nsec
        s.position[0] = m.position
        pr = self.msg_pressure[a]
        pr.header.stamp.sec, pr.header.stamp.nanosec = sec, nsec
        pr.position[0] = m.p1
        pr.position[1] = m.p2
        return s, pr

    def _publish_axes(self, meas, truth, silent: dict[str, bool], sensors: bool, sec: int, nsec: int,
                      filled: bool = False) -> None:
        """The DDS publishes of a sample set: sensor and pressure (with ``sensors``; ``filled``: the
        messages are filled already) and ground truth, per axis."""
        for a in self.axes:
            if silent[a]:
                self.stats[a].silenced += 1
            if sensors:
                s, pr = ((self.msg_sensor[a], self.msg_pressure[a]) if filled
                         else self._fill_samples(a, meas[a], sec, nsec))
                if not silent[a]:
                    self.pub_sensor[a].publish(s)
                self.pub_pressure[a].publish(pr)
            g = self.msg_truth[a]
            g.header.stamp.sec, g.header.stamp.nanosec = sec, nsec
            tr = truth[a]
            gp = g.position
            for i, key in enumerate(GROUND_TRUTH_FIELDS):
                gp[i] = tr[key]
            self.pub_truth[a].publish(g)

    def _step(self, currents: dict[str, float]) -> bool:
        """One period; True when the run has reached its end."""
        if any(s.active for s in self._soft.values()):
            currents = self._ramped(currents)
        self.plant.step(currents)
        k = self.plant.k
        if k % DIAG_EVERY_PERIODS == 0 and self.mode != "realtime":
            self._publish_diagnostics()
        if k % self._progress_every == 0:
            # One line per simulated second: the launcher's progress bar reads it from the log.
            self.get_logger().info(f"sim_time={self.plant.t:.3f} s")
        return k >= self.n_end

    # --- commands -----------------------------------------------------------------------------
    def _on_command(self, axis: str, msg) -> None:
        st = self.stats[axis]
        st.commands += 1
        ns = cv.stamp_to_ns(msg.header.stamp)
        u = cv.valve_current_value(msg)
        # lockstep (and before the start) only an answer to the current sample counts
        lock = self.mode == "lockstep" or (self.mode == "waiting" and self.clock_mode == "lockstep")
        t_expect = self.t_pub if self.clock_mode == "lockstep" else self.t0_wall_ns + self.t_pub
        if (lock and ns != t_expect) or self.mode == "ended":
            st.late += 1  # not an answer to the current sample (old, duplicate or from the future)
            return
        gate = self._gate[axis]
        now = time.monotonic()
        if self.mode in ("realtime", "free_run"):
            due = self._due_wall(ns)
        elif self.mode == "lockstep":
            due = now  # the answer to the current sample
        else:
            due = -math.inf  # realtime, not started: there is no sample to answer yet
        verdict = gate.offer(ns, due, now, u, record=self.mode in ("realtime", "free_run"))
        if verdict.applied:
            if verdict is Verdict.CLAMPED:
                st.clamped += 1
            self._soft[axis].command()
            if self.mode == "realtime":
                self.cmd_latency[axis].add(now - due)
        elif verdict is Verdict.NONFINITE:
            st.rejected += 1
            if st.rejected == 1 or st.rejected % 1000 == 0:
                self.get_logger().warning(f"{axis}: non-finite valve current {u!r} ignored ({st.rejected} "
                                          f"so far); the valve keeps {gate.current!r} A")
        elif verdict is Verdict.STALE:
            st.stale += 1
            if st.stale == 1 or st.stale % 1000 == 0:
                age = ("before the run started" if due == -math.inf
                       else f"stamped {(now - due) * 1e3:.1f} ms before its arrival")
                self.get_logger().warning(
                    f"{axis}: command {u!r} A {age} refused (valid {self.watchdog_timeout_s} s after its "
                    f"stamp; {st.stale} so far)")
            return
        else:
            st.late += 1  # not newer than the newest accepted command, or for a sample not yet due
            return  # (an answer that is refused does not complete a sample set)
        if self.mode in ("lockstep", "free_run") and ns == t_expect:
            self._answered[axis] = True
            if all(self._answered.values()):
                if self._pump_timer is not None:
                    return  # handed over in-process, maybe inside _publish_sample: the pump advances
                if self.mode == "free_run":
                    self._resume_lockstep()
                self._lockstep_advance()

    def _due_wall(self, ns: int) -> float:
        """Real time / free run: monotonic time (s) the sample stamped ``ns`` was due (SPEC 9.1)."""
        origin = self.t0_wall_ns if self.clock_mode == "realtime" else 0
        return self._pacer.due((ns - origin) / self.period_ns)

    def _held(self) -> dict[str, float]:
        return {a: g.current for a, g in self._gate.items()}

    def _pump(self) -> None:
        """Lockstep composed with the controller (SPEC 8.3): run the periods whose commands have all
        come, back to back, for at most PUMP_BUDGET_S; the commands come back inside
        ``_publish_sample`` through the in-process link. A complete answer in free run resumes
        lockstep here too."""
        if self.mode not in ("lockstep", "free_run") or not all(self._answered.values()):
            return
        if self.mode == "free_run":
            self._resume_lockstep()
        end = time.monotonic() + PUMP_BUDGET_S
        while True:
            self._lockstep_advance()
            if self.mode != "lockstep" or not all(self._answered.values()) or time.monotonic() >= end:
                return

    def _lockstep_advance(self) -> None:
        self.waiting_s += time.monotonic() - self._sample_wall
        if self._step(self._held()):
            self._finish()
        else:
            self._publish_sample()

    # --- modes --------------------------------------------------------------------------------
    def _start(self) -> None:
        self.start_wall = time.monotonic()
        self._last_diag_wall = self.start_wall
        # the stamp origin and the monotonic origin read together: a stamp maps to its due time
        # through this pair (SPEC 9.1), so nothing may run between the two reads
        self.t0_wall_ns = self.get_clock().now().nanoseconds
        now = time.monotonic()
        for g in self._gate.values():
            g.start(now)  # the watchdog counts from the start
        if self.clock_mode == "lockstep":
            self.mode = "lockstep"
            if self._link is not None:
                self._pump_timer = self.create_timer(PUMP_PERIOD_S, self._pump, clock=self._steady)
        else:
            self.mode = "realtime"
            self._start_wall_timer(now)
        # announces clock_mode, period_s and stamp_origin_ns before the first sample: a controller
        # sends no command before it knows them (controller_node, SPEC 8)
        self._publish_diagnostics()
        self.get_logger().info(f"graph ready: {self.mode} run started")
        if self.n_end <= 0:
            self._finish()
            return
        self._publish_sample()

    def _start_wall_timer(self, now: float | None = None) -> None:
        self._pacer.restart(time.monotonic() if now is None else now, self.plant.k)
        self._last_tick_wall = 0.0
        self._paced = True

    # --- the paced loop (node_support.run_nodes, SPEC 9.1) --------------------------------------
    def loop_deadline(self) -> float | None:
        """Monotonic time (s) the next period is due in real time / free run (before a realtime
        start: the next poll, START_POLL_S away), else None. The spin loop of the process sleeps in
        the executor until then and calls ``loop_tick``: an rclpy timer wakes through the
        EventsExecutor's timer thread and was measured ~10x later at p99 (README, "The realtime
        loop")."""
        if self._paced:
            return self._pacer.due(self.plant.k + 1)
        if self.clock_mode == "realtime" and self.mode == "waiting":
            # the run starts inside some callback: short slices, so the first tick is not a spin slice
            # (up to node_support.SPIN_SLICE_S) late; the soak saw a 50 ms gap -> stale -> watchdog
            return time.monotonic() + START_POLL_S
        return None

    def loop_tick(self) -> None:
        if self._paced:
            self._wall_tick()

    def _controller_lost(self) -> None:
        self.losses += 1
        missing = [a for a in self.axes if not self._answered[a]]
        self.get_logger().warning(
            f"no command for t = {self.t_pub * 1e-9:.6f} s on {missing} within {self.lockstep_timeout_s} s: "
            "controller lost, valves centred (0 A), free run at real-time pace")
        for g in self._gate.values():
            g.reset()
        self._centred(self.axes)
        self.waiting_s += time.monotonic() - self._sample_wall
        self.mode = "free_run"
        self._start_wall_timer()

    def _resume_lockstep(self) -> None:
        self.get_logger().warning(f"complete commands for t = {self.t_pub * 1e-9:.6f} s: lockstep resumed")
        self._paced = False
        self.mode = "lockstep"

    def _wall_tick(self) -> None:
        if self.mode not in ("realtime", "free_run"):
            return
        now = time.monotonic()
        rt = self.mode == "realtime"
        if rt and self._last_tick_wall:
            self.tick_gap.add(now - self._last_tick_wall)
        if rt:
            self.wake.add(now - self._pacer.due(self.plant.k + 1))
        self._last_tick_wall = now
        period = self.plant.period_s
        steps, drop = self._pacer.tick(now, self.plant.k)
        if steps <= 0:
            return
        if drop:
            self.overruns += drop
            if rt:
                self.t0_wall_ns += drop * self.period_ns  # stamps stay on the wall clock
            else:  # free run: stamps are sim time, which does not jump; answers to earlier samples
                for g in self._gate.values():  # would look drop periods fresher than they are
                    g.forget_before(self.t_pub)
            self.get_logger().warning(f"{drop * period:.3f} s behind the wall clock: {drop} periods given up "
                                      f"(overruns {self.overruns})")
            if rt:
                self._publish_diagnostics()  # the new stamp origin
        currents = {}
        for a in self.axes:
            st = self.stats[a]
            gate = self._gate[a]
            if gate.expired(now):
                if not st.tripped:
                    st.tripped = True
                    st.trips += 1
                    self._centred((a,))
                    if rt:
                        self.get_logger().warning(f"{a}: no valid command for {self.watchdog_timeout_s} s: "
                                                  "watchdog centres the valve (0 A)")
                gate.current = 0.0
            elif st.tripped:
                st.tripped = False
                self.get_logger().info(f"{a}: commands again, watchdog released")
            currents[a] = gate.current
        # catch up: every period is integrated and its ground truth published; only the newest
        # sensor/pressure sample goes out (the older ones are stale). Each earlier period of the
        # burst gets the command that was the latest when that period ended (replayed from the
        # arrival times), so a stall of this process does not merge the controller's steps.
        for i in range(steps):
            last = i == steps - 1
            if self._step(currents if last else self._replayed(now)):
                self._finish()
                return
            self._publish_sample(sensors=last)
            if not last:
                self.skipped += 1
        for g in self._gate.values():
            g.prune(now)
        if rt:
            self.lateness.add(time.monotonic() - self._pacer.due(self.plant.k))

    def _centred(self, axes) -> None:
        """The valves of ``axes`` were centred: their next commands re-engage with the soft start."""
        for a in axes:
            self._soft[a].centred()

    def _ramped(self, currents: dict[str, float]) -> dict[str, float]:
        """``currents`` through each axis's soft start (drillarm_plant.soft_start, SPEC 8.2)."""
        k = self.plant.k
        applied = self.plant.applied_current
        return {a: self._soft[a].limit(k, c, float(applied[a])) for a, c in currents.items()}

    def _replayed(self, now: float) -> dict[str, float]:
        """Currents over the catch-up period that starts at the plant's k: per axis the latest
        command that had arrived when the period was due to end (0 A if that command was older
        than the watchdog timeout)."""
        t_end = min(self._pacer.due(self.plant.k + 1), now)
        return {a: g.replayed(t_end) for a, g in self._gate.items()}

    def _play_reference(self) -> None:
        """Scenario player (SPEC 4.6, drillarm_plant.scenario_player): each new subscriber of
        /drillarm/trajectory gets the scenario's reference, one trajectory per axis (stamp 0 = start now
        before the run; later stamped so that the points keep their plant times)."""
        if self.pub_traj is None or self.mode == "ended":
            return
        n = self.pub_traj.get_subscription_count()
        if n <= self._traj_subs:
            self._traj_subs = n
            return
        self._traj_subs = n
        if self.mode == "waiting":
            msgs = trajectory_messages(self.plant.scenario)
        else:
            msgs = resend_messages(self.plant.scenario, self.clock_mode, self.t0_wall_ns)
        for msg in msgs:
            self.pub_traj.publish(msg)
        self.get_logger().info(f"scenario reference sent at t = {self.plant.t_ns * 1e-9:.3f} s "
                               f"({n} subscriber(s))")

    def _supervise(self) -> None:
        self._play_reference()
        if self.mode == "waiting":
            if self._graph_ready():
                if self._ready_since is None:
                    self._ready_since = time.monotonic()
                if time.monotonic() - self._ready_since >= self.start_delay_s:
                    self._start()
            else:
                self._ready_since = None
            return
        if self.mode == "lockstep":
            if time.monotonic() - self._sample_wall > self.lockstep_timeout_s:
                self._controller_lost()
        elif self.mode == "realtime":
            now = time.monotonic()
            if now - self._last_diag_wall >= DIAG_WALL_PERIOD_S:
                self._last_diag_wall = now
                self._publish_diagnostics()
        elif self.mode == "ended" and not self.done:
            now = time.monotonic()  # an ended lockstep plant that stays: says so every second
            if now - self._last_diag_wall >= ENDED_DIAG_PERIOD_S:
                self._last_diag_wall = now
                self._publish_diagnostics()

    def _finish(self) -> None:
        self._paced = False
        if self._pump_timer is not None:
            self._pump_timer.cancel()
        prev = self.mode
        self.mode = "ended"
        wall = time.monotonic() - self.start_wall
        self.get_logger().info(
            f"scenario end: {self.plant.k} periods, t = {self.plant.t:.6f} s in {wall:.3f} s wall "
            f"({self.plant.k / wall if wall > 0 else math.inf:.0f} periods/s, last mode {prev}), "
            f"waiting {self.waiting_s:.3f} s, controller losses {self.losses}")
        self._publish_diagnostics()
        if self.exit_at_end or self.clock_mode == "realtime":
            # A realtime run is over at the end of its scenario (wall time does not pause, nothing
            # is left to simulate): the node exits rather than stay alive without samples.
            # reliable delivery of the last samples before the process goes (acks ride on the DDS
            # heartbeat, so this takes up to a heartbeat period, ~3 s with Fast DDS defaults)
            for topic in sorted(wait_for_acks(self._all_publishers(), ACK_WAIT_S)):
                self.get_logger().warning(f"{topic}: not every subscriber acknowledged the last messages "
                                          f"within {ACK_WAIT_S:g} s")
            self.done = True

    def _all_publishers(self):
        out = [*self.pub_sensor.values(), *self.pub_pressure.values(), *self.pub_truth.values(),
               self.pub_diag]
        return out + ([self.pub_clock] if self.pub_clock is not None else [])

    # --- diagnostics --------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        p = self.plant
        ns = self._stamp_ns() if self.mode != "realtime" else self.get_clock().now().nanoseconds
        wall = time.monotonic() - self.start_wall if self.start_wall else 0.0
        statuses = []
        worst = "OK"
        for a in self.axes:
            st = self.stats[a]
            level = "WARN" if (st.tripped or st.rejected or st.clamped or st.stale) else "OK"
            msg = ("watchdog: valve centred" if st.tripped
                   else "bad commands seen" if level == "WARN" else "ok")
            statuses.append(cv.diagnostic_status(
                plant_axis_status(a), f"drillarm/{a}", level, msg,
                {"commands": st.commands, "rejected_nonfinite": st.rejected, "clamped": st.clamped,
                 "late_commands": st.late, "stale_commands": st.stale, "watchdog_trips": st.trips,
                 "watchdog_active": st.tripped,
                 "applied_current_A": float(p.applied_current[a]), "silenced_samples": st.silenced,
                 "reengage_ramped_periods": self._soft[a].ramped,
                 **self.cmd_latency[a].summary("command_latency")}))
            if level != "OK":
                worst = "WARN"
        if self.mode == "free_run":
            worst, node_msg = "ERROR", "controller lost: free run with centred valves"
        else:
            node_msg = self.mode
        announced = PlantAnnouncement(
            clock_mode=self.clock_mode, period_s=p.period_s, scenario=p.scenario.name, mode=self.mode,
            stamp_origin_ns=self.t0_wall_ns if self.clock_mode == "realtime" else 0)
        statuses.append(cv.diagnostic_status(
            PLANT_STATUS, "drillarm", worst, node_msg,
            {**announced.values(),
             "periods": p.k, "sim_time_s": p.t, "wall_s": wall, "waiting_time_s": self.waiting_s,
             "controller_losses": self.losses, "overruns": self.overruns, "end_periods": self.n_end,
             "skipped_samples": self.skipped,
             "late_samples": self.lateness.count_above(p.period_s),
             **self.lateness.summary("publish_lateness"), **self.tick_gap.summary("tick_interval"),
             **self.wake.summary("wake_lateness")}))
        self.pub_diag.publish(cv.diagnostic_array(ns, statuses))


def component(cli_args: list[str] | None = None) -> NodeSpec:
    """plant_node as one node of a process (``run_nodes``); ``cli_args``: its own ``--ros-args`` when
    it shares the process with other nodes (composition), None for the process-wide ones."""
    return NodeSpec("plant_node", PlantNode, cli_args)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run``: spin PlantNode until its run ends or SIGINT/SIGTERM."""
    return run_nodes([component()], args)


if __name__ == "__main__":
    sys.exit(main())
