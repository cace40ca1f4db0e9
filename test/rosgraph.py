"""Helpers for tests that run real ROS 2 nodes over real DDS (no mocks).

- :func:`lease_domain`: a ROS_DOMAIN_ID for one test, exclusive on this host (file lock),
  taken from a pool: ``DRILLARM_TEST_DOMAINS`` ("10-19" or "10,12,14"), else the single
  ``ROS_DOMAIN_ID`` of the environment, else one of 101..200. A fresh domain per test keeps
  a killed node's stale DDS participant (it lingers until its lease expires) out of the next
  test's graph; the least recently used free domain is handed out first.
- :func:`ros_env`: environment for a node subprocess (domain, LOCALHOST discovery, unbuffered
  logs).
- :func:`executable`, :func:`ros_args` and :class:`NodeProcess`: the launcher's own
  (drillarm_bringup.graph): ``<prefix>/lib/<pkg>/<exe>`` through the ament index, exactly what
  ``ros2 run <pkg> <exe>`` runs, with ``--ros-args`` parameters; output goes to a log file (no
  pipe that can fill up); ``stop`` sends SIGINT, then SIGTERM, then SIGKILL to the group.
- :class:`Graph`: an rclpy context + node in the test process on the same domain, to
  publish, collect messages, wait for endpoints and call parameter services.

Timeouts are generous (loaded 2-core machines); nothing here asserts a wall-clock time.
"""
from __future__ import annotations

import fcntl
import os
import random
import re
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from drillarm_bringup import graph
from drillarm_bringup.graph import executable, param_value, ros_args  # noqa: F401 - the tests' names
from drillarm_msgs_py import realtime

LOCK_DIR = Path(tempfile.gettempdir()) / "drillarm-ros-domains"
RESEND_S = 5.0  # wall: a request not answered within this is sent again (Graph.ask)


# --- domains ------------------------------------------------------------------------------
def parse_domain_pool(spec: str) -> list[int]:
    """'10-19' or '10,11,15' (or a mix) -> list of domain ids; ValueError for junk or ids > 232."""
    out: list[int] = []
    for part in spec.replace(" ", "").split(","):
        if not part:
            continue
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise ValueError(f"bad domain pool entry {part!r} in {spec!r} (use '10-19' or '10,11')")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) else lo
        if hi < lo:
            raise ValueError(f"bad domain range {part!r}")
        out.extend(range(lo, hi + 1))
    bad = [d for d in out if not 0 <= d <= 232]
    if bad or not out:
        raise ValueError(f"domain pool {spec!r}: ids must be 0..232 (Fast DDS port range), "
                         f"got {bad or 'none'}")
    return out


def default_domain_pool(environ: Mapping[str, str] | None = None) -> list[int]:
    env = os.environ if environ is None else environ
    if env.get("DRILLARM_TEST_DOMAINS"):
        return parse_domain_pool(env["DRILLARM_TEST_DOMAINS"])
    if env.get("ROS_DOMAIN_ID"):
        return parse_domain_pool(env["ROS_DOMAIN_ID"])
    return [random.randint(101, 200)]


class DomainLease:
    """An exclusively held ROS_DOMAIN_ID (flock on a file per id); release() or use as a context."""

    def __init__(self, domain_id: int, fh):
        self.domain_id = domain_id
        self._fh = fh

    def release(self) -> None:
        if self._fh is not None:
            try:
                os.utime(self._fh.name)  # mark as recently used
                fcntl.flock(self._fh, fcntl.LOCK_UN)
            finally:
                self._fh.close()
                self._fh = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lease_domain(pool: Sequence[int] | None = None, timeout_s: float = 300.0) -> DomainLease:
    """Lock a free domain of ``pool`` (least recently used first); waits while all are busy."""
    pool = list(pool) if pool is not None else default_domain_pool()
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + timeout_s
    while True:
        def age(d: int) -> float:
            p = LOCK_DIR / f"{d}.lock"
            return p.stat().st_mtime if p.exists() else 0.0
        for d in sorted(pool, key=age):
            fh = open(LOCK_DIR / f"{d}.lock", "a+")  # noqa: SIM115 (held by the lease)
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.close()
                continue
            return DomainLease(d, fh)
        if time.monotonic() > deadline:
            raise TimeoutError(f"no free ROS domain in {pool} after {timeout_s} s (locks in {LOCK_DIR})")
        time.sleep(0.2)


def ros_env(domain_id: int, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """os.environ plus the settings every test node needs."""
    env = dict(os.environ)
    env.update({
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONUNBUFFERED": "1",
        "RCUTILS_LOGGING_BUFFERED_STREAM": "0",
        "RCUTILS_COLORIZED_OUTPUT": "0",
    })
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; conflicts with the discovery range
    if extra:
        env.update(extra)
    return env


# --- node subprocess: the launcher's own process helper --------------------------------------
class NodeProcess(graph.NodeProcess):
    """A node started as ``ros2 run`` would start it (drillarm_bringup.graph, the class the launcher
    uses), in ``domain_id``, with output captured to ``log_path`` (a temporary file by default)."""

    def __init__(self, package: str, name: str, domain_id: int, params: Mapping[str, object] | None = None,
                 params_files: Iterable[str | Path] = (), log_path: str | Path | None = None,
                 node_name: str | None = None, extra_args: Sequence[str] = (),
                 env: Mapping[str, str] | None = None):
        if log_path is None:
            fd, log_path = tempfile.mkstemp(prefix=f"{name}-", suffix=".log")
            os.close(fd)
        super().__init__(node_name or name, package, name, dict(params or {}), list(params_files),
                         remap=node_name is not None, extra_args=list(extra_args), log_path=Path(log_path),
                         stop_timeout_s=15.0)
        # a realtime node gets the realtime environment, as the launcher starts it (SPEC 9.1); the mode
        # is read from ``params`` only (clock_mode; the recorder's mode): a node given clock_mode in a
        # params file warns at start instead
        mode = str(self.params.get("clock_mode", self.params.get("mode", "")))
        extra = {**realtime.process_env(mode), **(env or {})}
        self.start(env=ros_env(domain_id, extra))

    def wait(self, timeout_s: float | None = 60.0) -> int | None:
        """Exit code, or None if still running after ``timeout_s`` (a test never waits forever)."""
        return super().wait(timeout_s)


def deep_qos(profile, depth: int = 20000):
    """``profile`` with a deep reader queue: a test process that spins slower than a lockstep
    run publishes (thousands of messages per second) must not lose samples to KEEP_LAST."""
    from copy import copy

    out = copy(profile)
    out.depth = depth
    return out


# --- the test process's own node ------------------------------------------------------------
class Graph:
    """rclpy context + node on ``domain_id`` in this process; spun on demand (no thread)."""

    def __init__(self, domain_id: int, name: str = "test_graph", executor: str = "events"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.experimental import EventsExecutor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = (EventsExecutor(context=self.context) if executor == "events"
                         else SingleThreadedExecutor(context=self.context))
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self._traj_pub = None

    # publishing / collecting
    def publisher(self, topic: str, msg_type: type, qos):
        return self.node.create_publisher(msg_type, topic, qos)

    def collect(self, topic: str, msg_type: type, qos, callback: Callable[[Any], None] | None = None) -> list:
        """Subscribe (deep queue, see :func:`deep_qos`); every message is appended to the returned
        list (then ``callback`` runs)."""
        box: list = []

        def cb(msg):
            box.append(msg)
            if callback is not None:
                callback(msg)
        self.node.create_subscription(msg_type, topic, cb, deep_qos(qos))
        return box

    def subscribe(self, topic: str, msg_type: type, qos, callback: Callable[[Any], None]):
        """Subscribe with a deep queue (see :func:`deep_qos`)."""
        return self.node.create_subscription(msg_type, topic, callback, deep_qos(qos))

    # spinning
    def spin_once(self, timeout_s: float = 0.01) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def spin_for(self, duration_s: float) -> None:
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float = 60.0,
                   alive: Sequence[NodeProcess] = ()) -> bool:
        """Spin until ``predicate()`` is true (True) or timeout / a watched process exits (False)."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline or any(not p.running() for p in alive):
                return predicate()
            self.executor.spin_once(timeout_sec=0.02)
        return True

    # graph queries
    def wait_for_publishers(self, topics: Iterable[str], count: int = 1, timeout_s: float = 60.0,
                            alive: Sequence[NodeProcess] = ()) -> bool:
        topics = list(topics)
        return self.spin_until(lambda: all(self.node.count_publishers(t) >= count for t in topics),
                               timeout_s, alive)

    def wait_for_subscribers(self, topics: Iterable[str], count: int = 1, timeout_s: float = 60.0,
                             alive: Sequence[NodeProcess] = ()) -> bool:
        topics = list(topics)
        return self.spin_until(lambda: all(self.node.count_subscribers(t) >= count for t in topics),
                               timeout_s, alive)

    def wait_for_matched(self, endpoints: Iterable[Any], count: int = 1, timeout_s: float = 60.0,
                         alive: Sequence[NodeProcess] = ()) -> bool:
        """Publishers (matched subscriptions) / subscriptions (matched publishers) of this node."""
        eps = list(endpoints)

        def matched(e) -> int:
            if hasattr(e, "get_subscription_count"):
                return e.get_subscription_count()
            return e.get_publisher_count()
        return self.spin_until(lambda: all(matched(e) >= count for e in eps), timeout_s, alive)

    # parameters of another node
    def send_trajectory(self, msgs, alive: Sequence[NodeProcess] = (), timeout_s: float = 180.0,
                        acknowledged: Callable[[], bool] | None = None, resend_s: float = 1.0) -> None:
        """Publish JointTrajectory message(s) on /drillarm/trajectory once a controller subscribes (the
        plant's scenario player stands in: drillarm_plant.scenario_player.trajectory_messages).

        With ``acknowledged`` (e.g. the controller's trajectory_status shows it accepted or refused),
        the messages are published again every ``resend_s`` until it holds: the topic is VOLATILE, and
        a message published while only this side has matched the new writer is lost (the reader
        treats it as history when it matches later). A controller ignores a repeat of the message
        it took last, so a repeat changes nothing."""
        from drillarm_msgs_py import qos, topics
        from drillarm_msgs_py.types import MESSAGE_TYPES

        if self._traj_pub is None:
            self._traj_pub = self.publisher(topics.TRAJECTORY, MESSAGE_TYPES["trajectory"], qos.TRAJECTORY)
        assert self.wait_for_matched([self._traj_pub], 1, timeout_s, alive=alive), "no trajectory subscriber"
        batch = list(msgs) if isinstance(msgs, list | tuple) else [msgs]
        deadline = time.monotonic() + timeout_s
        while True:
            for m in batch:
                self._traj_pub.publish(m)
            if acknowledged is None:
                self.spin_for(0.05)
                return
            if self.spin_until(acknowledged, resend_s, alive=alive) or any(not p.running() for p in alive):
                return   # (a process that exited is the caller's to report)
            assert time.monotonic() < deadline, "the trajectory was never acknowledged"

    def ask(self, send: Callable[[], Any], what: str, timeout_s: float = 30.0) -> Any:
        """The result of the future ``send()`` returns, sending again every ``RESEND_S`` until one is
        answered within ``timeout_s`` (TimeoutError).

        Why again: a server sends its response only once the client's response reader has matched
        its response writer, and rmw_fastrtps waits 100 ms for that (``max_blocking_time``), then
        drops the response. A client is "ready" as soon as its own side has matched, so on a loaded
        host the first request of a new client can be answered into the void (ros2/rmw_fastrtps#390,
        #704). Every request sent here is idempotent (get, list, describe; set to the same values;
        enable / disable)."""
        deadline = time.monotonic() + timeout_s
        while True:
            fut = send()
            if self.spin_until(fut.done, min(RESEND_S, max(deadline - time.monotonic(), 0.0))):
                return fut.result()
            if time.monotonic() >= deadline:
                raise TimeoutError(f"{what}: no response within {timeout_s:g} s")

    def call(self, srv_type, name: str, request, timeout_s: float = 30.0):
        """Call a service of another node and return its response (AssertionError when it is not
        available, TimeoutError when it does not answer)."""
        client = self.node.create_client(srv_type, name)
        try:
            assert self.spin_until(client.service_is_ready, timeout_s), f"service {name} not available"
            return self.ask(lambda: client.call_async(request), f"service {name}", timeout_s)
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, values: Mapping[str, object], timeout_s: float = 30.0) -> list:
        """SetParameters on ``node_name``; returns the SetParametersResult list (successful, reason)."""
        from rclpy.parameter import Parameter

        params = [Parameter(k, value=v) for k, v in values.items()]
        return self.set_parameter_msgs(node_name, params, timeout_s)

    def set_parameter_msgs(self, node_name: str, msgs: Sequence[Any], timeout_s: float = 30.0) -> list:
        """SetParameters on ``node_name`` with rclpy Parameters or rcl_interfaces/Parameter messages as
        given (e.g. typed the way ``ros2 param load`` types them); returns the SetParametersResult list."""
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node_name)
        if not self._wait_services(client, timeout_s):
            raise TimeoutError(f"parameter services of {node_name} not available")
        res = self.ask(lambda: client.set_parameters(list(msgs)), f"set_parameters on {node_name}", timeout_s)
        return list(res.results)

    def get_parameters(self, node_name: str, names: Sequence[str], timeout_s: float = 30.0) -> dict:
        from rclpy.parameter import parameter_value_to_python
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node_name)
        if not self._wait_services(client, timeout_s):
            raise TimeoutError(f"parameter services of {node_name} not available")
        res = self.ask(lambda: client.get_parameters(list(names)), f"get_parameters on {node_name}",
                       timeout_s)
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values, strict=True)}

    def list_parameters(self, node_name: str, timeout_s: float = 30.0) -> list[str]:
        """ListParameters on ``node_name`` (what ``ros2 param list`` shows): every name, any depth."""
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node_name)
        if not self._wait_services(client, timeout_s):
            raise TimeoutError(f"parameter services of {node_name} not available")
        res = self.ask(client.list_parameters, f"list_parameters on {node_name}", timeout_s)
        return sorted(res.result.names)

    def describe_parameters(self, node_name: str, names: Sequence[str], timeout_s: float = 30.0) -> dict:
        """DescribeParameters on ``node_name`` (what ``ros2 param describe`` shows): name -> descriptor."""
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node_name)
        if not self._wait_services(client, timeout_s):
            raise TimeoutError(f"parameter services of {node_name} not available")
        res = self.ask(lambda: client.describe_parameters(list(names)), f"describe_parameters on {node_name}",
                       timeout_s)
        return dict(zip(names, res.descriptors, strict=True))

    def _wait_services(self, client, timeout_s: float) -> bool:
        return self.spin_until(client.services_are_ready, timeout_s)

    def close(self) -> None:
        try:
            self.executor.shutdown()
        except Exception:  # noqa: BLE001 - best effort at teardown
            pass
        try:
            self.node.destroy_node()
        finally:
            if self.context.ok():
                self.context.shutdown()

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- diagnostics ------------------------------------------------------------------------------
def diagnostic_statuses(arrays: Iterable[Any], name: str) -> list[tuple[int, str, dict[str, str]]]:
    """(level, message, values) of each status named ``name`` in DiagnosticArray messages, in order."""
    out = []
    for arr in arrays:
        for st in arr.status:
            if st.name == name:
                level = st.level if isinstance(st.level, int) else int.from_bytes(st.level, "little")
                out.append((level, st.message, {kv.key: kv.value for kv in st.values}))
    return out
