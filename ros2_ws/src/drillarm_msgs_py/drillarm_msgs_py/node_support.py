"""What every drillarm node process shares: parameter errors and ranges, and the ``main()`` loop.

The loop owns SIGINT/SIGTERM: the handler only sets a flag, checked between bounded spin slices,
so a stop never lands inside a callback (rclpy's own handler shuts the context down under a
running timer callback, whose publish then raises; and a background job of a non-interactive
shell inherits SIGINT as ignored). A node that cannot start because of its parameters exits
with ``EXIT_INVALID_PARAMETERS`` after logging the reason, so launchers and tests can tell it
from a crash.
"""
from __future__ import annotations

import signal
from collections.abc import Callable
from dataclasses import fields

from rcl_interfaces.msg import FloatingPointRange, IntegerRange

from . import realtime

EXIT_INVALID_PARAMETERS = 2
"""Process exit code of a node refused at start because of a parameter."""

SPIN_SLICE_S = 0.1
"""Longest spin slice, s: how late a stop request or the node's ``done`` flag is seen."""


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
        try:
            if f.name == "cpus":  # an empty list has no type of its own
                d.type = ParameterType.PARAMETER_INTEGER_ARRAY
                v = node.declare_parameter(name, list(getattr(defaults, f.name)), d).value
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


def run_node(make_node: Callable[[], object], name: str, args: list[str] | None = None, *,
             after_stop: Callable[[Callable[[float], None], list[int]], None] | None = None,
             cleanup: Callable[[], None] | None = None) -> int:
    """Initialise rclpy, build the node, spin it until it is ``done`` or stopped; the exit code.

    ``make_node`` raises ``ParameterError`` for an invalid parameter (logged as fatal, exit
    ``EXIT_INVALID_PARAMETERS``). The node may have a ``done`` flag (its run is over) and an
    ``exit_code`` (returned; 0 if it has none). ``after_stop(spin, signals)`` runs once the
    loop has ended (e.g. the recorder drains its queues): ``spin(timeout_s)`` spins one slice,
    ``signals`` lists the stop signals received so far (a second one should cut it short).
    ``cleanup()`` runs last, also after an error (e.g. the recorder finalises its bag). A node
    with ``realtime_settings`` (:func:`declare_realtime`) gets them applied before the first spin.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future

    stop: list[int] = []
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    node = None
    code = 0
    try:
        try:
            node = make_node()
        except ParameterError as exc:
            rclpy.logging.get_logger(name).fatal(f"invalid parameters, not starting: {exc}")
            return EXIT_INVALID_PARAMETERS
        settings = getattr(node, "realtime_settings", None)
        if settings is not None:
            rep = realtime.apply(settings)
            log = node.get_logger()
            for w in rep.warnings:
                log.warning(f"real-time setting refused: {w}")
            log.info(f"real-time settings: {rep.summary()}")
        ex = EventsExecutor()
        ex.add_node(node)
        never = Future()

        def spin(timeout_s: float) -> None:
            ex.spin_until_future_complete(never, timeout_sec=timeout_s)

        # Bounded slices that loop in C++ (EventsExecutor.spin() of rclpy 7.1.6 neither runs
        # callbacks nor stops on SIGINT; spin_once costs a Python round trip per callback).
        while rclpy.ok() and not getattr(node, "done", False) and not stop:
            spin(SPIN_SLICE_S)
        if after_stop is not None and rclpy.ok():
            after_stop(spin, stop)
        code = int(getattr(node, "exit_code", 0))
        ex.shutdown()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if cleanup is not None:
            try:
                cleanup()
            except Exception as exc:  # noqa: BLE001 - report it, and still tear the node down
                rclpy.logging.get_logger(name).error(f"cleanup failed: {type(exc).__name__}: {exc}")
                code = code or 1
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
