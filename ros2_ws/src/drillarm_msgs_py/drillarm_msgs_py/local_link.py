"""In-process delivery of the control loop's messages between composed nodes (SPEC 8.3).

When plant_node and controller_node share a process (``compose``), the loop's messages
(sensor and pressure samples to the controller, valve currents to the plant) are handed from
the publishing node to the subscribing node's callback directly, as ros2_control hands the
hardware interface's state to its controllers. Each is still published over DDS as well, so
the recorder, ``ros2 topic echo`` and the bags see the same graph as in separate processes.
Only the loop's own subscriptions are replaced: the subscriber does not also take its DDS
copy, which is what saves the middleware's take, deserialisation and executor dispatch.

Delivery is synchronous: ``publish`` runs the local handlers at once, in the publisher's
thread, inside the publisher's callback. A handler that raises does not abort the publisher's
callback: the link takes the handler's node out (nothing more is delivered to it or taken from
it) and keeps the exception in ``failures``, which the process's spin loop reports as that
node's failure (node_support.run_nodes), as the executor would for a callback of its own.
A handler must not re-enter its publisher:
the plant only marks a lockstep sample set complete when its command arrives this way, and
advances from its own pump timer (plant_node, SPEC 8.3), so the call stack stays bounded over
a lockstep run and the executor's other callbacks get their turn. (A deferred delivery
through the executor was tried first: rclpy 7.1's EventsExecutor has no guard conditions,
and resetting a cancelled zero-period timer there made every other timer of the process fire
on each reset.)

A sample set goes out as one *batch* (``batch()``): the plant hands every axis's samples over first
and publishes them over DDS after; what a handler's node sends over DDS meanwhile (``defer``: the
controller's valve_current, reference and estimate copies) waits until the batch's last in-process
delivery. So the second axis's command does not wait for the first axis's DDS publishes (~15 us
each, SPEC 8.3), only for its control step.

The link is process-wide (one per composed process) and off unless ``enable()`` was called
(``compose`` does, when it composes a plant and a controller). Nodes that run alone never
see it. Plain Python, no rclpy.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

NODE_ATTR = "drillarm_node"
"""Attribute set on an exception raised by a local handler: the node whose handler raised
(node_support.culprit reads this first)."""


@dataclass
class _Handler:
    node: object
    call: Callable[[object], None]


@dataclass
class LocalLink:
    """Topic (resolved name) -> in-process handlers and publishers."""

    handlers: dict[str, list[_Handler]] = field(default_factory=dict)
    publishers: dict[str, list[object]] = field(default_factory=dict)
    delivered: int = 0
    """Messages handed to a handler."""
    failures: list[BaseException] = field(default_factory=list)
    """Exceptions of handlers not yet reported (each names its node in ``NODE_ATTR``)."""
    _dead: set[int] = field(default_factory=set)
    _open: int = 0
    _deferred: list[tuple[object, Callable[[], None]]] = field(default_factory=list)

    # --- registration ------------------------------------------------------------------------
    def subscribe(self, node, topic: str, call: Callable[[object], None]) -> None:
        """``call(msg)`` for every message ``publish``-ed on ``topic`` in this process."""
        self.handlers.setdefault(topic, []).append(_Handler(node, call))

    def advertise(self, node, topic: str) -> None:
        """``node`` publishes ``topic`` through the link (counted by ``publisher_count``)."""
        self.publishers.setdefault(topic, []).append(node)

    def drop_node(self, node) -> None:
        """Forget every handler and publisher of ``node`` (it failed or is being destroyed); what it
        publishes afterwards is not delivered."""
        self._dead.add(id(node))
        for topic, hs in self.handlers.items():
            self.handlers[topic] = [h for h in hs if h.node is not node]
        for topic, ps in self.publishers.items():
            self.publishers[topic] = [p for p in ps if p is not node]

    def subscriber_count(self, topic: str) -> int:
        return len(self.handlers.get(topic, ()))

    def publisher_count(self, topic: str) -> int:
        return len(self.publishers.get(topic, ()))

    # --- delivery ----------------------------------------------------------------------------
    def publish(self, sender, topic: str, msg) -> None:
        """Hand ``msg`` from node ``sender`` to the local handlers of ``topic``. A handler that raises
        is dropped with its node, and its exception kept in ``failures``."""
        if id(sender) in self._dead:
            return
        for h in self.handlers.get(topic, ()):
            try:
                h.call(msg)
            except Exception as exc:  # noqa: BLE001 - the handler's node failed, not the sender
                setattr(exc, NODE_ATTR, h.node)
                self.failures.append(exc)
                self.drop_node(h.node)
                continue
            self.delivered += 1

    def defer(self, node, call: Callable[[], None]) -> None:
        """Run ``call()`` (a DDS publish of ``node``'s) when the open batch ends, or now when none is
        open. A call that raises is reported as ``node``'s failure, as a handler's is; a node that
        failed sends nothing more."""
        if id(node) in self._dead:
            return
        if self._open:
            self._deferred.append((node, call))
        else:
            call()

    def batch(self) -> _Batch:
        """``with link.batch():`` the in-process deliveries inside it go first; the ``defer``-ed calls
        run, in order, when the outermost batch ends."""
        return _Batch(self)

    def _end_batch(self) -> None:
        self._open -= 1
        if self._open:
            return
        while self._deferred:
            node, call = self._deferred.pop(0)
            if id(node) in self._dead:
                continue
            try:
                call()
            except Exception as exc:  # noqa: BLE001 - that node's publish failed, not the batch's owner
                setattr(exc, NODE_ATTR, node)
                self.failures.append(exc)
                self.drop_node(node)

    def next_failure(self) -> BaseException | None:
        """The oldest handler exception not yet reported (and forget it), or None."""
        return self.failures.pop(0) if self.failures else None


class _Batch:
    """Context of :meth:`LocalLink.batch`."""

    __slots__ = ("_link",)

    def __init__(self, link: LocalLink):
        self._link = link

    def __enter__(self) -> LocalLink:
        self._link._open += 1
        return self._link

    def __exit__(self, *exc) -> None:
        self._link._end_batch()


_LINK: LocalLink | None = None


def enable() -> LocalLink:
    """Turn the link on for this process (before its nodes are built); returns it."""
    global _LINK
    if _LINK is None:
        _LINK = LocalLink()
    return _LINK


def disable() -> None:
    global _LINK
    _LINK = None


def get() -> LocalLink | None:
    """The process's link, or None when its nodes talk over DDS only (the default)."""
    return _LINK


def matched_subscriptions(pub) -> int:
    """Subscriptions matched by the rclpy publisher ``pub``: over DDS plus, with the link on, the
    in-process handlers of its topic (what a node waits for before its first sample or command)."""
    n = pub.get_subscription_count()
    return n + _LINK.subscriber_count(pub.topic_name) if _LINK is not None else n
