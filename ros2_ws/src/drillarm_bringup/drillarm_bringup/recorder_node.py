"""recorder_node: record every drillarm topic into a rosbag2 MCAP bag (SPEC 8).

    ros2 run drillarm_bringup recorder_node --ros-args -p out_dir:=runs -p name:=my_run \\
        -p axes:="['slew','pitch']" -p scenario:=paper_slew -p controller:=pltv_mpc -p mode:=lockstep

Subscribes to ``drillarm_msgs_py.topics.all_topics(axes)`` (the per-axis topics, ``/clock``
and ``/diagnostics``) with the contract's QoS (``drillarm_msgs_py.qos.for_kind``; only the
reader queue is deeper, ``history_depth``, see ``reader_qos``) as *raw* subscriptions: the
serialized CDR bytes go into the bag as received. The subscriptions are *polled*: they live
on a helper node ``<node name>_io`` that no executor spins, and a steady timer takes every
queued message of every topic each ``poll_period_s`` (the DDS reader queues hold them
meanwhile). That costs one Python call per message instead of an executor dispatch and a
wake-up of the Python thread per message, so the recorder keeps up with a lockstep run
instead of draining a backlog at its end. Per message the only Python work is the take, a
peek at the 8-byte stamp that every drillarm type starts with (``header.stamp`` /
``clock``, right after the 4-byte CDR encapsulation header) and the append to the current
MCAP chunk.

Bag: ``<out_dir>/<name>/<name>_0.mcap`` + ``metadata.yaml`` (see ``bag.py``).
- ``log_time`` = the middleware's receive time of the message (``received_timestamp``, ns
  since the Unix epoch, system clock; the poll does not delay it); ``publish_time`` = the
  message's own stamp (sample time; sim time in lockstep). Within a chunk the messages of one
  poll are written topic by topic, so log times are ordered per topic, not across topics
  (MCAP readers order by log time). The recorder ignores ``use_sim_time`` (forced False): it
  needs no clock.
- Chunks of ``chunk_size_kib`` and a flush every ``flush_period_s`` of wall time: a SIGKILL
  loses at most that much (plus what waited in the reader queues for the next poll, at most
  ``poll_period_s``).
- SIGINT / SIGTERM: the messages still queued are recorded (until ``DRAIN_IDLE_S`` without
  any, at most ``DRAIN_MAX_S``; a second signal stops at once), then the recorder's final status
  (its totals, gaps and late messages) goes out on /diagnostics and into the bag (its last recorder
  status is the run's, not one from up to ``diagnostics_period_s`` before the end), then the bag is
  finalised (MCAP summary, ``metadata.yaml``) and the node exits 0.
- An existing bag folder is never overwritten: with an explicit ``name`` the node logs an
  error and exits with code 2; with the default name (``drillarm_<YYYYmmdd-HHMMSS>``) a taken
  name gets a suffix ``_1``, ``_2``, ... (a restarted recorder starts a new bag).
- Self-describing: parameters ``scenario``, ``controller``, ``mode``, ``axes``, ``period_s`` are
  written to the MCAP metadata record ``drillarm`` (at start) and ``metadata.yaml`` custom_data.
  Those of ``scenario``, ``controller``, ``mode`` left empty are learned from the graph
  (``RunLearner``: plant_node's and controller_node's /diagnostics announce them); each time
  something is learned a new ``drillarm`` record is written (readers take the last one).

Gaps and late messages (reported in the log at the end and on ``/diagnostics`` every
``diagnostics_period_s``): per periodic topic (types.PERIODIC_KINDS), a stamp not later than
the previous one counts as *late*; the *gaps* are the sample stamps missing between the first
and the last stamp, ``round((last - first) / period) + 1 - (received - late)``, with ``period``
= ``period_s`` (or, when 0, the smallest stamp step seen). A gap means the publisher skipped
that sample or the message was lost before the recorder (a reliable KEEP_LAST reader that
falls more than ``depth`` messages behind); the two cannot be told apart here. The end-of-run
log also compares each topic's count with the number of ``/clock`` ticks.

Which topic says what: the plant publishes ``ground_truth`` (and ``/clock`` in lockstep) for
every period, so their gaps (``loss_gaps``) are messages lost on the way or periods a
realtime plant gave up; a realtime plant that catches up after a stall skips the stale
``sensor``/``pressure`` samples on purpose (its ``skipped_samples``). On the controller's
topics a gap is a sample it did not answer and a *late* message a repeated stamp (a realtime
controller with stale input sends 0 A every tick stamped with the last sample).
"""
from __future__ import annotations

import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from drillarm_msgs_py import conversions, qos, topics, types
from drillarm_msgs_py.diagnostics import CONTROLLER_PREFIX, PLANT_STATUS, RECORDER_STATUS, PlantAnnouncement
from drillarm_msgs_py.schema import setting

from .bag import BagWriter

NS = 1_000_000_000
DRAIN_IDLE_S = 0.2
"""After SIGINT/SIGTERM: keep recording until no message has come for this long, s ..."""
DRAIN_MAX_S = 3.0
"""... but at most this long, s."""
FINAL_STATUS_ACK_S = 1.0
"""After the drain: wait at most this long for the final status to reach the recorder's own reader, s."""
_STAMP_LE = struct.Struct("<iI").unpack_from
_STAMP_BE = struct.Struct(">iI").unpack_from


@dataclass(frozen=True)
class RecorderParams:
    """ROS parameters of recorder_node (SI units), one schema (drillarm_msgs_py.schema): all fixed at
    start (read-only: a bag's folder, topics and chunking cannot change while it is written)."""

    out_dir: str = setting("runs", "folder that receives the bag folder")
    name: str = setting("", "bag folder name; empty = drillarm_<YYYYmmdd-HHMMSS>; an existing folder is "
                        "never overwritten (exit 2)")
    axes: tuple[str, ...] = setting(topics.AXES, "axes whose topics are recorded (slew, pitch)")
    scenario: str = setting("", "run description stored in the bag; empty = learned from plant_node's "
                            "/diagnostics")
    controller: str = setting("", "run description stored in the bag; empty = learned from controller_node's "
                              "/diagnostics")
    mode: str = setting("", "clock mode stored in the bag; empty = learned from the plant", choices=(
        "", "lockstep", "realtime"))
    period_s: float = setting(0.001, "expected sample period for gap counting; 0 = the smallest stamp step "
                              "seen", unit="s", range=(0.0, 10.0))
    chunk_size_kib: int = setting(256, "MCAP chunk size (uncompressed)", unit="KiB", range=(1, 1 << 20))
    flush_period_s: float = setting(1.0, "wall-clock period of forced chunk flushes (bounds what a SIGKILL "
                                    "loses)", unit="s", range=(0.01, 3600.0))
    diagnostics_period_s: float = setting(1.0, "wall-clock period of the recorder's /diagnostics status",
                                          unit="s", range=(0.01, 3600.0))
    compression: str = setting("none", "MCAP chunk compression", choices=("none", "zstd", "lz4"))
    history_depth: int = setting(10000, "depth of the reader queues, messages per topic (reader_qos)",
                                 unit="messages", range=(1, 10_000_000))
    poll_period_s: float = setting(0.005, "wall-clock period of taking the queued messages (at most "
                                   "history_depth per topic may arrive in between)", unit="s",
                                   range=(1e-4, 1.0))

    def validate(self) -> None:
        for a in self.axes:
            topics.sensor(a)  # ValueError for an unknown axis
        if not self.axes:
            raise ValueError("axes is empty: nothing to record")
        if self.period_s < 0:
            raise ValueError(f"period_s must be >= 0, got {self.period_s}")
        if (self.chunk_size_kib <= 0 or self.flush_period_s <= 0 or self.diagnostics_period_s <= 0
                or not self.poll_period_s > 0):
            raise ValueError("chunk_size_kib, flush_period_s, diagnostics_period_s and poll_period_s must be "
                             "positive")
        if self.history_depth < 1:
            raise ValueError(f"history_depth must be >= 1, got {self.history_depth}")
        if "/" in self.name or self.name in (".", ".."):
            raise ValueError(f"name must be a plain folder name, got {self.name!r}")

    def bag_name(self) -> str:
        return self.name or time.strftime("drillarm_%Y%m%d-%H%M%S")

    def open_bag(self, **kw) -> BagWriter:
        """A new bag folder in ``out_dir``: ``name`` or, by default, a fresh time-stamped name
        (suffix ``_N`` when taken). FileExistsError for an explicit name that exists."""
        base = self.bag_name()
        for i in range(1000):
            name = base if i == 0 else f"{base}_{i}"
            try:
                return BagWriter(Path(self.out_dir) / name, **kw)
            except FileExistsError:
                if self.name:
                    raise
        raise FileExistsError(f"no free bag folder name {base}_N in {self.out_dir}")


@dataclass
class TopicStats:
    """Per-topic counters updated on the hot path (plain attributes, no method calls)."""

    topic: str
    periodic: bool
    count: int = 0
    late: int = 0
    first: int = 0
    last: int = 0
    min_step: int = 2**62

    def gaps(self, period_ns: int) -> int:
        if not self.periodic or self.count - self.late < 2:
            return 0
        step = period_ns if period_ns > 0 else self.min_step
        expected = round((self.last - self.first) / step) + 1
        return max(0, expected - (self.count - self.late))


@dataclass
class RecorderStats:
    topics: dict[str, TopicStats] = field(default_factory=dict)

    def totals(self, period_ns: int) -> tuple[int, int, int]:
        n = sum(s.count for s in self.topics.values())
        gaps = sum(s.gaps(period_ns) for s in self.topics.values())
        late = sum(s.late for s in self.topics.values())
        return n, gaps, late

    def loss_gaps(self, period_ns: int) -> int:
        """Gaps on the topics the plant publishes every period (ground truth, /clock)."""
        return sum(s.gaps(period_ns) for s in self.topics.values()
                   if s.topic == topics.CLOCK or s.topic.endswith("/ground_truth"))


def reader_qos(contract, depth: int):
    """The contract's QoS (``drillarm_msgs_py.qos``: reliability, durability, history kind,
    deadline, liveliness - every policy that decides whether endpoints match) with a deeper
    reader queue. Depth is local to the reader and plays no part in matching; a reliable
    reader acknowledges a sample once it is in its queue, so with ``depth`` = 10000 (10 s at
    1 kHz) a recorder that gets no CPU for a while (2 cores shared with plant and controller
    in a lockstep run faster than real time) buffers instead of overwriting samples."""
    from rclpy.qos import QoSProfile

    return QoSProfile(history=contract.history, depth=max(int(depth), contract.depth),
                      reliability=contract.reliability, durability=contract.durability,
                      deadline=contract.deadline, lifespan=contract.lifespan, liveliness=contract.liveliness,
                      liveliness_lease_duration=contract.liveliness_lease_duration,
                      avoid_ros_namespace_conventions=contract.avoid_ros_namespace_conventions)


def make_callback(write, channel_id: int, st: TopicStats):
    """The per-message step of one topic: stamp peek, append, count. ``on_message(data, t)``
    with ``t`` the receive time (ns since the Unix epoch)."""
    periodic = st.periodic

    def on_message(data: bytes, t: int) -> None:
        try:
            sec, nsec = (_STAMP_LE if data[1] else _STAMP_BE)(data, 4)
            stamp = sec * NS + nsec
        except (struct.error, IndexError):
            stamp = 0
        write(channel_id, t, stamp if stamp > 0 else 0, data)
        if not periodic:  # several publishers, irregular (/diagnostics): no stamp bookkeeping
            st.count += 1
            return
        if st.count:
            d = stamp - st.last
            if d > 0:
                st.last = stamp
                if d < st.min_step:
                    st.min_step = d
            else:
                st.late += 1
        else:
            st.first = st.last = stamp
        st.count += 1

    return on_message


class RunLearner:
    """Fills the run description (``scenario``, ``controller``, ``mode``) that the parameters left
    empty from the nodes' own announcements on /diagnostics: plant_node's status (``scenario``,
    ``clock_mode``) and a ``controller_node/<axis>`` status (``controller``). A parameter that is set
    always wins. Only /diagnostics messages are decoded (10-20 Hz), and only until all is known."""

    KEYS = ("scenario", "controller", "mode")

    def __init__(self, custom: dict[str, str], on_learned) -> None:
        self.custom = custom
        self.on_learned = on_learned
        from rclpy.serialization import deserialize_message

        self._decode = lambda data: deserialize_message(data, types.MESSAGE_TYPES["diagnostics"])

    def missing(self) -> list[str]:
        return [k for k in self.KEYS if not self.custom.get(k)]

    def learn(self, data: bytes) -> None:
        missing = self.missing()
        if not missing:
            return
        try:
            msg = self._decode(data)
        except Exception:  # noqa: BLE001 - a malformed diagnostics message teaches nothing
            return
        got: dict[str, str] = {}
        for st in msg.status:
            vals = conversions.diagnostic_values(st)
            if st.name == PLANT_STATUS:
                ann = PlantAnnouncement.from_values(vals)
                if "scenario" in missing and ann.scenario:
                    got["scenario"] = ann.scenario
                if "mode" in missing and ann.clock_mode:
                    got["mode"] = ann.clock_mode
            elif (st.name.startswith(CONTROLLER_PREFIX) and "controller" in missing
                  and vals.get("controller")):
                got["controller"] = vals["controller"]
        if got:
            self.custom.update(got)
            self.on_learned(got)

    def wrap(self, on_message):
        def on_diag(data: bytes, t: int) -> None:
            on_message(data, t)
            if self.missing():
                self.learn(data)
        return on_diag


def _unused_callback(_data: bytes) -> None:
    """rclpy needs a callback per subscription; the polled ones never run theirs."""


def _declare_params(node) -> RecorderParams:
    from drillarm_msgs_py.node_support import declare_group

    p = declare_group(node, "", RecorderParams)
    p.validate()
    return p


class Recorder:
    """Subscriptions, bag and bookkeeping of recorder_node (owns no executor)."""

    def __init__(self, node, params: RecorderParams) -> None:
        import rclpy
        from rclpy.clock import Clock, ClockType

        self.node = node
        self.params = params
        self.log = node.get_logger()
        self.custom = {"scenario": params.scenario, "controller": params.controller, "mode": params.mode,
                       "axes": ",".join(params.axes), "period_s": repr(float(params.period_s)),
                       "recorder": "drillarm_bringup/recorder_node"}
        self.bag = params.open_bag(chunk_size=params.chunk_size_kib * 1024, compression=params.compression,
                                   custom_data=self.custom)
        self.bag_dir = self.bag.path
        self.bag.add_metadata("drillarm", self.custom)
        self.learner = RunLearner(self.custom, self._learned)
        self.period_ns = int(round(params.period_s * NS))
        self.stats = RecorderStats()
        # the polled subscriptions: on a node no executor spins (see the module docstring)
        # Local arguments win over the process-wide ones: a launcher's global "-r __node:=..."
        # would otherwise give the helper the main node's name, and "-p use_sim_time:=true" a
        # /clock subscription; global topic remappings still apply to its subscriptions.
        io_name = f"{node.get_name()}_io"
        self.io_node = rclpy.create_node(io_name, namespace=node.get_namespace(), context=node.context,
                                         cli_args=["--ros-args", "-r", f"__node:={io_name}",
                                                   "-p", "use_sim_time:=false"],
                                         start_parameter_services=False, enable_rosout=False)
        self._readers = []
        for name in topics.all_topics(params.axes):
            kind = types.kind_of(name)
            profile = qos.for_kind(kind)  # what the publishers offer (contract), recorded in the bag
            cid = self.bag.add_topic(name, types.TYPE_NAMES[kind], [profile])
            st = TopicStats(name, periodic=kind in types.PERIODIC_KINDS)
            self.stats.topics[name] = st
            sub = self.io_node.create_subscription(types.MESSAGE_TYPES[kind], name, _unused_callback,
                                                   reader_qos(profile, params.history_depth), raw=True)
            cb = make_callback(self.bag.write, cid, st)
            if kind == "diagnostics" and self.learner.missing():
                cb = self.learner.wrap(cb)
            self._readers.append((sub.handle, sub.msg_type, cb))
        self.diag_pub = node.create_publisher(types.MESSAGE_TYPES["diagnostics"], topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.t0 = time.monotonic()
        self._last_diag = (self.t0, 0)
        self.timers = [node.create_timer(params.poll_period_s, self.poll, clock=steady),
                       node.create_timer(params.flush_period_s, self.bag.flush, clock=steady),
                       node.create_timer(params.diagnostics_period_s, self.publish_diagnostics, clock=steady)]
        self.log.info(f"recording {len(self._readers)} topics to {self.bag_dir}")

    def _learned(self, what: dict[str, str]) -> None:
        """New run description from the graph: a new ``drillarm`` metadata record (readers take the
        last one) and, at close, metadata.yaml's custom_data (``self.custom`` is the bag's dict)."""
        self.bag.add_metadata("drillarm", self.custom)
        self.log.info("learned from the graph: " + ", ".join(f"{k}={v}" for k, v in what.items()))

    def poll(self) -> None:
        """Record every message queued on every topic."""
        if self.bag.closed:
            return
        for handle, msg_type, on_message in self._readers:
            with handle:
                take = handle.take_message
                while (got := take(msg_type, True)) is not None:
                    data, info = got
                    on_message(data, info["received_timestamp"] or time.time_ns())  # 0: rmw gave none

    def status(self) -> tuple[str, str, dict[str, object]]:
        n, gaps, late = self.stats.totals(self.period_ns)
        now = time.monotonic()
        t_prev, n_prev = self._last_diag
        rate = (n - n_prev) / (now - t_prev) if now > t_prev else 0.0
        self._last_diag = (now, n)
        values: dict[str, object] = {"messages": n, "gaps": gaps, "late": late,
                                     "loss_gaps": self.stats.loss_gaps(self.period_ns),
                                     "messages_per_s": round(rate, 1),
                                     "bytes_written": self.bag.bytes_written, "bag": str(self.bag_dir)}
        for s in self.stats.topics.values():
            g = s.gaps(self.period_ns)
            if g or s.late:
                values[f"gaps {s.topic}"] = g
                values[f"late {s.topic}"] = s.late
        level = "WARN" if gaps or late else "OK"
        return level, f"{n} messages, {gaps} gaps, {late} late", values

    def publish_diagnostics(self) -> None:
        level, msg, values = self.status()
        st = conversions.diagnostic_status(RECORDER_STATUS, "drillarm", level, msg, values)
        self.diag_pub.publish(conversions.diagnostic_array(time.time_ns(), [st]))

    def report(self) -> str:
        clock = self.stats.topics.get(topics.CLOCK)
        ticks = clock.count if clock else 0
        lines = [f"bag {self.bag_dir}: {self.bag.message_count} messages",
                 f"{'topic':40s} {'count':>8s} {'gaps':>6s} {'late':>6s} {'vs /clock':>9s}"]
        for s in self.stats.topics.values():
            vs = f"{s.count - ticks:+d}" if s.periodic and ticks else ""
            lines.append(f"{s.topic:40s} {s.count:8d} {s.gaps(self.period_ns):6d} {s.late:6d} {vs:>9s}")
        return "\n".join(lines)

    def close(self) -> None:
        if self.bag.closed:
            return
        try:
            self.poll()  # what came after the last timer tick
        except Exception as exc:  # noqa: BLE001 - whatever the middleware says, the bag gets finalised
            self.log.warning(f"last poll failed ({exc}); finalising the bag with what was recorded")
        self.bag.close()
        try:
            self.io_node.destroy_node()
        except Exception:  # noqa: BLE001 - the context may be gone already; nothing is left to lose
            pass
        _, gaps, late = self.stats.totals(self.period_ns)
        flag = " (GAPS/LATE MESSAGES)" if gaps or late else ""
        text = f"bag finalised{flag}\n{self.report()}"
        if gaps or late:
            self.log.warning(text)
        else:
            self.log.info(text)


def component(cli_args: list[str] | None = None):
    """recorder_node as one node of a process (``node_support.run_nodes``): the node, its drain
    after the stop and the bag's finalisation. ``cli_args``: its own ``--ros-args`` when it
    shares the process with other nodes (composition), None for the process-wide ones."""
    import rclpy
    from drillarm_msgs_py.node_support import NodeSpec, ParameterError, declare_realtime
    from drillarm_msgs_py.realtime import RealtimeSettings
    from rclpy.parameter import Parameter

    RECORDER_REALTIME = RealtimeSettings(priority=50)

    state: dict[str, Recorder] = {}

    def make_node(**kw):
        node = rclpy.create_node("recorder_node", **kw)
        # The recorder needs no ROS clock; a sim-time /clock subscription would only cost CPU.
        node.set_parameters([Parameter("use_sim_time", value=False)])
        try:
            params = _declare_params(node)
            # realtime runs: above every normal task and level with the loop (plant and controller use 50):
            # a loop that saturates a slow machine would starve a lower-priority recorder, and the bag is
            # what the run is judged by (KEEP_LAST reader queues: a full queue loses messages)
            node.realtime_settings = declare_realtime(node, params.mode == "realtime", RECORDER_REALTIME)
            state["rec"] = Recorder(node, params)
        except (ValueError, FileExistsError) as exc:
            node.destroy_node()
            raise ParameterError(str(exc)) from exc
        return node

    def drain(spin, signals: list[int]) -> None:
        # what the publishers have delivered (and got acknowledged) may still wait in the reader
        # queues: record until nothing comes for DRAIN_IDLE_S (at most DRAIN_MAX_S; a second
        # signal stops at once)
        rec = state["rec"]
        end = time.monotonic() + DRAIN_MAX_S
        last = -1
        while len(signals) < 2 and time.monotonic() < end and rec.bag.message_count != last:
            last = rec.bag.message_count
            spin(DRAIN_IDLE_S)
        if len(signals) < 2 and not rec.bag.closed:
            # the final status into the bag: acknowledged by every reader, its own included (then it is
            # in that reader's queue), and taken
            from rclpy.duration import Duration

            rec.publish_diagnostics()
            rec.diag_pub.wait_for_all_acked(Duration(nanoseconds=int(FINAL_STATUS_ACK_S * 1e9)))
            rec.poll()

    def close() -> None:
        if "rec" in state:
            state["rec"].close()  # MCAP summary and metadata.yaml, also after an error

    return NodeSpec("recorder_node", make_node, cli_args, after_stop=drain, cleanup=close)


def main(argv: list[str] | None = None) -> int:
    from drillarm_msgs_py.node_support import run_nodes

    # SIGINT/SIGTERM only set a flag checked between spin slices (run_nodes), so both always
    # finalise the bag: rclpy's own handlers raise KeyboardInterrupt, which can be swallowed
    # inside a callback, and a background job of a non-interactive shell ignores SIGINT.
    return run_nodes([component()], argv)


if __name__ == "__main__":
    sys.exit(main())
