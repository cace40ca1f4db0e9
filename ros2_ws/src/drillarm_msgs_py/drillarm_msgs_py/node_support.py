"""What every drillarm node process shares: parameter errors and ranges, and the ``main()`` loop.

``run_nodes`` spins one or several nodes (composition: one process, one EventsExecutor, each
node with its own name, parameters and topics) and is the only place that owns signals and
spin; ``run_node`` is its one-node form that each node's ``main()`` calls.

The loop owns SIGINT/SIGTERM: the handler only sets a flag, checked between bounded spin slices,
so a stop never lands inside a callback (rclpy's own handler shuts the context down under a
running timer callback, whose publish then raises; and a background job of a non-interactive
shell inherits SIGINT as ignored). A node that cannot start because of its parameters exits
with ``EXIT_INVALID_PARAMETERS`` after logging the reason, so launchers and tests can tell it
from a crash.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

from rcl_interfaces.msg import FloatingPointRange, IntegerRange

from . import local_link, realtime, schema

EXIT_INVALID_PARAMETERS = 2
"""Process exit code of a node refused at start because of a parameter."""

SPIN_SLICE_S = 0.1
"""Longest spin slice, s: how late a stop request or the node's ``done`` flag is seen."""
ACK_WAIT_S = 5.0
"""Before a node process exits: total wall time to wait for every matched reader to acknowledge what
its nodes published, s. A reliable writer resends a lost sample only while its process lives (on
the DDS heartbeat, ~3 s with Fast DDS defaults), so a reader that lagged at the end (the recorder
on a loaded machine) would lose the last messages. A dead reader never acknowledges: one budget."""
ACK_SLICE_S = 0.1
"""One wait of that budget, s: how late a second stop signal is seen."""


class ParameterError(ValueError):
    """An invalid parameter value (the message says which and why)."""


def float_range(lo: float, hi: float) -> list[FloatingPointRange]:
    """A parameter descriptor's continuous range [lo, hi] (``floating_point_range``)."""
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def integer_range(lo: int, hi: int) -> list[IntegerRange]:
    """A parameter descriptor's integer range [lo, hi], step 1 (``integer_range``)."""
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


def declare_realtime(node, active: bool, defaults: realtime.RealtimeSettings | None = None
                     ) -> realtime.RealtimeSettings | None:
    """Declare the ``realtime.*`` parameters of ``node`` (read-only, from RealtimeSettings' fields;
    default values from ``defaults``); the settings to apply when ``active`` (clock_mode realtime),
    else None. ``run_node`` applies the node's ``realtime_settings`` once the node is built."""
    defaults = defaults or realtime.RealtimeSettings()
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType
    from rclpy.exceptions import ParameterException

    values = {}
    for f in fields(realtime.RealtimeSettings):
        name = f"realtime.{f.name}"
        d = ParameterDescriptor(name=name, description=f.metadata["description"], read_only=True)
        if f.name == "priority":
            d.integer_range = integer_range(*realtime.PRIORITY_RANGE)
        elif f.name == "busy_wait_s":
            d.floating_point_range = float_range(*realtime.BUSY_WAIT_RANGE_S)
        try:
            if f.name == "cpus":  # an empty list has no type of its own
                d.type = ParameterType.PARAMETER_INTEGER_ARRAY
                # `cpus: []` in a parameter file (a ros2 param dump): rcl gives it no type (NOT_SET),
                # which would leave the parameter uninitialised; it is the empty list
                ov = _override(node, name, _NO_OVERRIDE)
                empty = ov is None
                if ov is _NO_OVERRIDE or empty:
                    v = node.declare_parameter(name, [] if empty else list(getattr(defaults, f.name)), d,
                                               ignore_override=empty).value
                else:  # a given list: declared by type, since an empty default would type it BYTE_ARRAY
                    from rclpy.parameter import Parameter

                    v = node.declare_parameter(name, Parameter.Type.INTEGER_ARRAY, d).value
                v = tuple(int(c) for c in (v or ()))
            else:
                v = node.declare_parameter(name, getattr(defaults, f.name), d).value
        except ParameterException as exc:
            raise ParameterError(f"parameter {name}: {exc}") from None
        values[f.name] = v
    try:
        settings = realtime.RealtimeSettings(**values).validate()
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    return settings if active else None


_NO_OVERRIDE = object()
"""``_override``'s answer for "no value given" when None is a value (an untyped ``[]``)."""


def _override(node, name: str, missing=None):
    """The value given for ``name`` by a parameter file or ``-p`` (``missing`` if none). rclpy keeps
    them in ``Node._parameter_overrides`` (no public accessor in rclpy 7.1); read only here."""
    ov = getattr(node, "_parameter_overrides", {}).get(name)
    return missing if ov is None else ov.value


def declare_setting(node, name: str, cls, field_name: str, default):
    """Declare the parameter ``name`` from the schema field ``cls.<field_name>`` (drillarm_msgs_py.schema):
    fixed type, description, unit, range, read-only flag; default ``default``. A value from a parameter
    file or ``-p`` is first coerced to the declared type (an int or a number written as a string, e.g.
    ``"1e-07"``, for a float; an integral float for an int, as the configuration files are read) and
    checked against the field's Spec, so a bad value is refused with the schema's reason
    (ParameterError naming the parameter). Returns the declared value."""
    from rclpy.exceptions import ParameterException

    value = default
    ov = _override(node, name)
    try:
        if ov is not None:
            value = schema.coerce(cls, field_name, ov)
        schema.check(cls, field_name, value)
    except ValueError as exc:
        raise ParameterError(f"parameter {name}: {exc}") from None
    try:
        return node.declare_parameter(name, list(value) if isinstance(value, tuple) else value,
                                      schema.descriptor(cls, field_name, name), ignore_override=True).value
    except ParameterException as exc:
        raise ParameterError(f"parameter {name}: {exc}") from None


def add_number_coercion(node) -> None:
    """Take an integer or a number written as a string for a parameter declared as a double, in every
    set of ``node`` (a pre-set callback): ``ros2 param set x 2`` and ``ros2 param load`` of a dumped
    file (which re-reads ``1e-07`` with PyYAML as the string '1e-07') set the number. Nothing else is
    converted: a double for an integer parameter stays a type error (refused by rclpy)."""
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter

    def pre_set(params):
        out = []
        for p in params:
            if (p.type_ in (Parameter.Type.INTEGER, Parameter.Type.STRING) and node.has_parameter(p.name)
                    and node.describe_parameter(p.name).type == ParameterType.PARAMETER_DOUBLE):
                try:
                    p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
                except ValueError:
                    pass  # not a number: rclpy refuses the wrong type with the reason
            out.append(p)
        return out

    node.add_pre_set_parameters_callback(pre_set)


def declare_group(node, prefix: str, cls, defaults=None):
    """Declare every field of the schema dataclass ``cls`` (drillarm_msgs_py.schema) as the parameter
    ``<prefix><field>`` with its descriptor (fixed type, description, unit, range, read-only;
    :func:`declare_setting`), and return the validated instance (defaults from ``defaults``).
    ParameterError names a bad value."""
    base = defaults if defaults is not None else cls()
    values = {f.name: declare_setting(node, prefix + f.name, cls, f.name, getattr(base, f.name))
              for f in fields(cls)}
    try:
        return schema.build(cls, values, base)
    except ValueError as exc:
        raise ParameterError(f"parameter {prefix}{exc}") from None


def group_update(cls, prefix: str, current, params) -> tuple[object, list[str]]:
    """``current`` with the run-time sets in ``params`` (rclpy Parameters named ``<prefix><field>``)
    applied and validated; returns (new instance, names taken). ValueError names a bad value."""
    values, taken = {}, []
    for p in params:
        if p.name.startswith(prefix) and p.name[len(prefix):] in {f.name for f in fields(cls)}:
            values[p.name[len(prefix):]] = p.value
            taken.append(p.name)
    if not values:
        return current, taken
    try:
        return schema.build(cls, values, current), taken
    except ValueError as exc:
        raise ValueError(f"{prefix}{exc}") from None


@dataclass
class NodeSpec:
    """One node of a process: how to build it and what it needs around the spin loop.

    ``make_node(**kw)`` builds the node; ``kw`` is ``cli_args=<cli_args>`` when ``cli_args`` is
    given (the node's own ``--ros-args``: name remap, ``-p`` overrides, params files, as
    ``ros2 run`` would pass them; composition), else empty (the process-wide arguments
    apply). ``after_stop(spin, signals)`` runs once the loop has ended (e.g. the recorder
    drains its queues): ``spin(timeout_s)`` spins one slice of the shared executor,
    ``signals`` lists the stop signals received so far (a second one should cut it short).
    ``cleanup()`` runs last, also after an error (e.g. the recorder finalises its bag).
    """

    name: str
    make_node: Callable[..., object]
    cli_args: list[str] | None = None
    after_stop: Callable[[Callable[[float], None], list[int]], None] | None = None
    cleanup: Callable[[], None] | None = None


def run_node(make_node: Callable[[], object], name: str, args: list[str] | None = None, *,
             after_stop: Callable[[Callable[[float], None], list[int]], None] | None = None,
             cleanup: Callable[[], None] | None = None) -> int:
    """Initialise rclpy, build the node, spin it until it is ``done`` or stopped; the exit code.

    One node per process (``ros2 run``): ``run_nodes`` with a single ``NodeSpec``.
    A node with ``realtime_settings`` (:func:`declare_realtime`) gets them applied before the first
    spin (in a composed process: the settings of its highest-priority node).
    """
    return run_nodes([NodeSpec(name, make_node, None, after_stop, cleanup)], args)


def failed_node_line(name: str, exc: BaseException) -> str:
    """The one log line that names a node whose callback raised (launchers look for it)."""
    return f"node {name} failed: {type(exc).__name__}: {exc}"


def culprit(exc: BaseException, nodes: dict[str, object]) -> str | None:
    """Which of ``nodes`` (name -> node) raised ``exc`` out of the executor, from its traceback.

    An exception out of an in-process delivery (``local_link``) names the node whose handler
    raised, not the publisher whose callback the executor ran. Otherwise the outermost frame
    whose ``self`` is one of the nodes, or an object holding one in its ``node`` attribute (e.g.
    the recorder's ``Recorder``), names it; else the outermost frame in the module of a node's
    class. None if neither (a callback of no known node).
    """
    by_id = {id(n): name for name, n in nodes.items()}
    handler_node = getattr(exc, local_link.NODE_ATTR, None)  # raised in an in-process delivery
    if handler_node is not None and id(handler_node) in by_id:
        return by_id[id(handler_node)]
    files = {}
    for name, n in nodes.items():
        mod = sys.modules.get(type(n).__module__)
        f = getattr(mod, "__file__", None)
        if f and not type(n).__module__.startswith("rclpy"):
            files.setdefault(os.path.realpath(f), name)
    by_file = None
    tb = exc.__traceback__
    while tb is not None:
        fr = tb.tb_frame
        obj = fr.f_locals.get("self")
        for cand in (obj, getattr(obj, "node", None)):
            if cand is not None and id(cand) in by_id:
                return by_id[id(cand)]
        if by_file is None:
            by_file = files.get(os.path.realpath(fr.f_code.co_filename))
        tb = tb.tb_next
    return by_file


def wait_for_acks(publishers: Sequence[object], budget_s: float,
                  interrupted: Callable[[], bool] = lambda: False) -> set[str]:
    """Wait, ``budget_s`` in all, until every reliable publisher of ``publishers`` has every message
    acknowledged by every matched reader (a dead reader never acks: one budget for all); the topics
    still waiting after it (or when ``interrupted``)."""
    from rclpy.duration import Duration

    end = time.monotonic() + budget_s
    pending = list(publishers)
    while pending and time.monotonic() < end and not interrupted():
        pending = [pub for pub in pending
                   if not pub.wait_for_all_acked(Duration(nanoseconds=int(ACK_SLICE_S * 1e9)))]
    return {pub.topic_name for pub in pending}


def run_nodes(specs: Sequence[NodeSpec], args: list[str] | None = None, *,
              grace_after: Callable[[str], float] | None = None, process_name: str | None = None) -> int:
    """Initialise rclpy, build the nodes, spin them in ONE executor until one is ``done`` or
    the process is stopped; the exit code. The single owner of signals and spin.

    A node may have a ``done`` flag (its run is over: the loop ends for all) and an
    ``exit_code`` (the first non-zero one is returned; 0 if none). Nodes are built in the
    given order; ``make_node`` raising ``ParameterError`` is logged as fatal (exit
    ``EXIT_INVALID_PARAMETERS``), any other exception while building as an error (exit 1),
    naming the node, and the nodes built so far are cleaned up.

    A callback that raises (composition: several nodes share the executor) does not kill the
    others silently: the node it belongs to is named (``culprit``) in an error line
    (``failed_node_line``) with the traceback and taken out of the executor; the others keep
    spinning for ``grace_after(name)`` s more (0 by default; a launcher keeps plant and
    recorder running so the bag shows the arm's response), then every ``after_stop`` and
    ``cleanup`` runs (the bag is finalised) and the exit code is 1.
    """
    import traceback

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future

    stop: list[int] = []
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    log = rclpy.logging.get_logger(process_name or specs[0].name)
    built: list[tuple[NodeSpec, object]] = []
    code = 0
    try:
        for spec in specs:
            try:
                node = spec.make_node(**({} if spec.cli_args is None else {"cli_args": list(spec.cli_args)}))
            except ParameterError as exc:
                rclpy.logging.get_logger(spec.name).fatal(f"invalid parameters, not starting: {exc}")
                return EXIT_INVALID_PARAMETERS
            except Exception as exc:  # noqa: BLE001 - name the node, then clean up the others
                log.error(f"{failed_node_line(spec.name, exc)} (while starting)\n{traceback.format_exc()}")
                return 1
            built.append((spec, node))
        nodes = {spec.name: node for spec, node in built}
        rt = [s for s in (getattr(node, "realtime_settings", None) for _, node in built) if s is not None]
        busy_s = 0.0
        if rt:  # one process, one set of settings: its most demanding node's
            settings = max(rt, key=lambda r: r.priority)
            busy_s = max(r.busy_wait_s for r in rt)
            settings = replace(settings, busy_wait_s=busy_s)
            rep = realtime.apply(settings)
            for w in rep.warnings:
                log.warning(f"real-time setting refused: {w}")
            # the environment warnings come before the summary line, so that a reader who waits for the
            # summary (the tests, a supervisor) has seen every warning of the start by then
            for w in realtime.environment_warnings():
                log.warning(w)
            log.info(f"real-time settings: {rep.summary()}")
        ex = EventsExecutor()
        for node in nodes.values():
            ex.add_node(node)
        never = Future()

        def spin(timeout_s: float) -> None:
            ex.spin_until_future_complete(never, timeout_sec=timeout_s)

        def running() -> bool:
            return rclpy.ok() and not stop and not any(getattr(n, "done", False) for n in nodes.values())

        failed: list[str] = []

        def fail(exc: Exception) -> str:
            """A callback raised out of the executor: name its node, take that node out."""
            nonlocal code
            name = culprit(exc, {k: v for k, v in nodes.items() if k not in failed}) or "<unknown>"
            tb = "".join(traceback.format_exception(exc))
            log.error(f"{failed_node_line(name, exc)}; stopping the run\n{tb}")
            code = 1
            if name in nodes and name not in failed:
                failed.append(name)
                ex.remove_node(nodes[name])
                if link is not None:  # nothing more is handed to it, and its publishes stop with it
                    link.drop_node(nodes[name])
            return name

        def spin_after_stop(timeout_s: float) -> None:
            try:
                spin(timeout_s)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:  # noqa: BLE001 - another node's callback, not the hook's
                fail(exc)

        grace_end: float | None = None
        link = local_link.get()
        paced = [(name, n) for name, n in nodes.items() if hasattr(n, "loop_deadline")]

        def run_due() -> float:
            """Call ``loop_tick`` of every paced node whose deadline has come; s to the next deadline
            (inf when none is paced now)."""
            nxt = math.inf
            for name, n in paced:
                if name in failed:
                    continue
                d = n.loop_deadline()
                if d is not None and d <= time.monotonic():
                    n.loop_tick()
                    d = n.loop_deadline()
                if d is not None:
                    nxt = min(nxt, d - time.monotonic())
            return max(nxt, 0.0)

        # Bounded slices that loop in C++ (EventsExecutor.spin() of rclpy 7.1.6 neither runs
        # callbacks nor stops on SIGINT; spin_once costs a Python round trip per callback). A paced
        # node (plant_node in real time: ``loop_deadline``/``loop_tick``) is ticked from this loop,
        # the slice ending at its next deadline: that wakes on time where an rclpy timer did not;
        # with realtime.busy_wait_s the last part of the wait is spent awake (SPEC 9.1).
        spun = True
        while running() and (grace_end is None or time.monotonic() < grace_end):
            try:
                slice_s = (SPIN_SLICE_S if grace_end is None
                           else min(SPIN_SLICE_S, grace_end - time.monotonic()))
                to_deadline = run_due() if paced else math.inf
                if to_deadline <= busy_s and spun:  # (the executor gets a slice every period)
                    end = time.monotonic() + to_deadline
                    while time.monotonic() < end:
                        pass
                    spun = False
                    continue
                if to_deadline < math.inf:
                    # paced: one event at a time, up to the deadline. spin_until_future_complete leaks
                    # ~32 B per call in rclpy 7.1.6 (native, not collectable; measured), which at one
                    # call a period grew the plant 18 MB in a 10 min soak; spin_once does not.
                    ex.spin_once(timeout_sec=min(slice_s, max(to_deadline - busy_s, 0.0)))
                else:
                    spin(slice_s)
                spun = True
                failure = link.next_failure() if link is not None else None
                if failure is not None:  # a handler raised inside another node's callback (one per turn)
                    raise failure
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:  # noqa: BLE001 - a node's callback raised: name it, stop the run
                name = fail(exc)
                left = [k for k in nodes if k not in failed]
                grace = float(grace_after(name)) if grace_after is not None and left else 0.0
                if grace <= 0:
                    break
                if grace_end is None:
                    log.warning(f"{', '.join(left)} keep running for {grace:g} s")
                    grace_end = time.monotonic() + grace
        for spec, _node in built:
            if spec.after_stop is not None and spec.name not in failed and rclpy.ok():
                try:
                    spec.after_stop(spin_after_stop, stop)
                except Exception as exc:  # noqa: BLE001 - the remaining hooks and cleanups still run
                    log.error(f"{failed_node_line(spec.name, exc)} (after the stop)\n"
                              f"{traceback.format_exc()}")
                    code = 1
        for _, node in built:
            code = code or int(getattr(node, "exit_code", 0))
        if rclpy.ok() and code == 0:  # (a node that refused to run or failed has nothing to deliver)
            late = wait_for_acks([pub for _, node in built for pub in node.publishers], ACK_WAIT_S,
                                 lambda: len(stop) >= 2)
            if late:
                log.warning(f"not every reader acknowledged the last messages within {ACK_WAIT_S:g} s: "
                            f"{', '.join(sorted(late))}")
        ex.shutdown()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for spec, _node in reversed(built):
            if spec.cleanup is not None:
                try:
                    spec.cleanup()
                except Exception as exc:  # noqa: BLE001 - report it, and still tear the node down
                    rclpy.logging.get_logger(spec.name).error(f"cleanup failed: {type(exc).__name__}: {exc}")
                    code = code or 1
        for _, node in reversed(built):
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
