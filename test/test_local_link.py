"""The in-process link of composed plant and controller (drillarm_msgs_py.local_link, SPEC 8.3).

Pure: plain objects stand in for the nodes (the link only keeps them as identities). What the
graph does with it (bit for bit equal bags, the failure of a composed node named, real time) is
asserted in test_layouts.py and test_composed_realtime.py.
"""
from __future__ import annotations

import pytest
from drillarm_msgs_py import local_link
from drillarm_msgs_py.local_link import NODE_ATTR, LocalLink
from drillarm_msgs_py.node_support import culprit


class _Node:
    def __init__(self, name: str):
        self.name = name


def test_off_unless_enabled():
    local_link.disable()
    assert local_link.get() is None
    try:
        a = local_link.enable()
        assert local_link.get() is a and local_link.enable() is a  # one per process
    finally:
        local_link.disable()
    assert local_link.get() is None


def test_delivers_synchronously_in_order_and_counts_endpoints():
    link = LocalLink()
    plant, ctrl, other = _Node("plant"), _Node("ctrl"), _Node("other")
    got: list[tuple[str, object]] = []
    link.advertise(plant, "/s")
    link.subscribe(ctrl, "/s", lambda m: got.append(("ctrl", m)))
    link.subscribe(other, "/s", lambda m: got.append(("other", m)))
    assert link.subscriber_count("/s") == 2 and link.publisher_count("/s") == 1
    assert link.subscriber_count("/none") == 0 and link.publisher_count("/none") == 0
    msg = object()
    link.publish(plant, "/s", msg)
    assert got == [("ctrl", msg), ("other", msg)]  # at once, the same object, registration order
    link.publish(plant, "/none", msg)  # no handler: nothing happens
    assert link.delivered == 2


def test_a_handler_that_raises_takes_only_its_node_out():
    link = LocalLink()
    plant, bad, good = _Node("plant"), _Node("bad"), _Node("good")
    got = []

    def boom(_m):
        raise RuntimeError("handler failed")

    link.subscribe(bad, "/s", boom)
    link.subscribe(good, "/s", got.append)
    link.subscribe(bad, "/other", got.append)
    link.advertise(bad, "/cmd")
    link.subscribe(plant, "/cmd", got.append)
    link.publish(plant, "/s", 1)   # does not raise into the publisher
    assert got == [1]              # the next handler still ran
    exc = link.next_failure()
    assert isinstance(exc, RuntimeError) and getattr(exc, NODE_ATTR) is bad
    assert link.next_failure() is None
    # the failed node is out: nothing is handed to it, what it publishes is not delivered
    link.publish(plant, "/s", 2)
    link.publish(plant, "/other", 3)
    link.publish(bad, "/cmd", 4)
    assert got == [1, 2]
    assert link.subscriber_count("/s") == 1 and link.publisher_count("/cmd") == 0


def test_culprit_names_the_handlers_node_not_the_publisher():
    link = LocalLink()
    plant, ctrl = _Node("plant"), _Node("ctrl")

    def boom(_m):
        raise ValueError("x")

    link.subscribe(ctrl, "/s", boom)
    link.publish(plant, "/s", None)
    exc = link.next_failure()
    assert link.next_failure() is None
    assert culprit(exc, {"plant_node": plant, "controller_node": ctrl}) == "controller_node"


@pytest.mark.parametrize("exc_type", [KeyboardInterrupt, SystemExit])
def test_process_exits_are_not_swallowed(exc_type):
    link = LocalLink()

    def stop(_m):
        raise exc_type()

    link.subscribe(_Node("ctrl"), "/s", stop)
    with pytest.raises(exc_type):
        link.publish(_Node("plant"), "/s", None)


def test_a_batch_delivers_every_axis_before_any_deferred_publish():
    """The plant hands both axes' samples over inside one batch; the controller's DDS copies (defer)
    wait for the batch's end, so the second axis's command does not wait for the first's publishes."""
    link = LocalLink()
    plant, ctrl = _Node("plant"), _Node("ctrl")
    order: list[str] = []

    def on_sample(axis):
        def handle(_m):
            order.append(f"step {axis}")
            link.publish(ctrl, f"/{axis}/cmd", axis)                   # the command in-process at once
            link.defer(ctrl, lambda: order.append(f"dds {axis}"))     # its DDS copy later
        return handle

    for axis in ("slew", "pitch"):
        link.subscribe(ctrl, f"/{axis}/s", on_sample(axis))
        link.subscribe(plant, f"/{axis}/cmd", lambda m: order.append(f"cmd {m}"))
    with link.batch():
        for axis in ("slew", "pitch"):
            link.publish(plant, f"/{axis}/s", None)
        with link.batch():               # nested: the outermost end runs the deferred calls
            pass
        assert order == ["step slew", "cmd slew", "step pitch", "cmd pitch"]
    assert order[4:] == ["dds slew", "dds pitch"]
    link.defer(ctrl, lambda: order.append("now"))   # no batch open: runs at once
    assert order[-1] == "now"


def test_a_deferred_publish_that_raises_takes_only_its_node_out():
    link = LocalLink()
    bad, good = _Node("bad"), _Node("good")
    ran = []

    def boom():
        raise RuntimeError("publish failed")

    with link.batch():
        link.defer(bad, boom)
        link.defer(bad, lambda: ran.append("bad again"))    # its node is out by then: not run
        link.defer(good, lambda: ran.append("good"))
    assert ran == ["good"]
    exc = link.next_failure()
    assert isinstance(exc, RuntimeError) and getattr(exc, NODE_ATTR) is bad
    assert link.next_failure() is None
    link.publish(bad, "/s", 1)                      # and what it publishes is not delivered
    with link.batch():
        link.defer(bad, lambda: ran.append("later"))
    assert ran == ["good"]
