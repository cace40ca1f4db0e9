"""compose: several drillarm nodes in ONE process and one executor (ROS 2 composition).

    ros2 run drillarm_bringup compose [--grace S] \\
        --node drillarm_bringup/recorder_node --ros-args -r __node:=recorder_node -p out_dir:=runs ... \\
        --node drillarm_control/controller_node --ros-args -r __node:=controller_node -p ... \\
        --node drillarm_plant/plant_node --ros-args -r __node:=plant_node -p ...

Each ``--node PKG/EXE`` names a node as ``ros2 run PKG EXE`` does; what follows up to the next
``--node`` is that node's own ``--ros-args`` (name remap, ``-p`` overrides, params files), so
it gets the same name, parameters and topics as when it runs alone. The node is the same
class as in its own process: ``PKG.EXE.component(cli_args)`` (a
``drillarm_msgs_py.node_support.NodeSpec``), built in the given order and spun with the others
by ``node_support.run_nodes`` in one rclpy EventsExecutor. A message between two composed
nodes then needs no cross-process wake-up (SPEC 8.1): the lockstep loop runs several times
faster than with one process per node.

The run ends when a node is ``done`` (the plant at the scenario's end, ``exit_at_end``) or on
SIGINT/SIGTERM; then the recorder drains and finalises its bag, and the exit code is the first
non-zero one of the nodes. A node whose callback raises is named in the log (``node <name>
failed: ...``); the others keep running for ``--grace`` s (not after the plant failed: it is
the clock), the bag is finalised and the exit code is 1.

With both a plant_node and a controller_node in the process, the loop's samples and commands go
between them through the in-process link (``drillarm_msgs_py.local_link``, SPEC 8.3: handed to
the other node's callback directly, and still published over DDS for everyone else);
``--no-local-link`` keeps them on DDS only (for comparison).

Fault injection (tests only, off by default): ``--fault-raise NODE@T`` adds to node NODE a
callback that raises ``RuntimeError`` at the first simulated time >= T s (lockstep): a handler
of its samples through the in-process link (the controller composed with the plant), else a
``/clock`` subscription, i.e. an exception out of a callback of that node (``RaiseAt``).
"""
from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace

NODE_FLAG = "--node"
PLANT = "drillarm_plant/plant_node"
"""The node that is the run's clock: after it failed, nothing moves, so no grace period."""
CONTROLLER = "drillarm_control/controller_node"


@dataclass(frozen=True)
class NodeArgs:
    """One ``--node PKG/EXE [--ros-args ...]`` group of the command line."""

    kind: str
    cli_args: list[str]

    @property
    def node_name(self) -> str | None:
        """The ``-r __node:=NAME`` remap of its arguments, if any."""
        a = self.cli_args
        for i, tok in enumerate(a[:-1]):
            if tok in ("-r", "--remap") and a[i + 1].startswith("__node:="):
                return a[i + 1].split(":=", 1)[1]
        return None


def split_argv(argv: Sequence[str]) -> tuple[list[str], list[NodeArgs]]:
    """(the composer's own options, the node groups) of a command line."""
    argv = list(argv)
    own: list[str] = []
    while argv and argv[0] != NODE_FLAG:
        own.append(argv.pop(0))
    groups: list[NodeArgs] = []
    while argv:
        argv.pop(0)  # --node
        if not argv or argv[0].startswith("-"):
            raise ValueError(f"{NODE_FLAG} needs PKG/EXE")
        kind = argv.pop(0)
        rest: list[str] = []
        while argv and argv[0] != NODE_FLAG:
            rest.append(argv.pop(0))
        if rest and rest[0] != "--ros-args":
            raise ValueError(f"{kind}: its arguments must start with --ros-args, got {rest[0]!r}")
        groups.append(NodeArgs(kind, rest))
    return own, groups


def component_of(kind: str, cli_args: list[str]):
    """The NodeSpec of node ``PKG/EXE`` (module ``PKG.EXE``, function ``component``)."""
    pkg, _, exe = kind.partition("/")
    if not pkg or not exe or "/" in exe:
        raise ValueError(f"node {kind!r}: expected PKG/EXE, e.g. drillarm_plant/plant_node")
    try:
        mod = importlib.import_module(f"{pkg}.{exe}")
    except ImportError as exc:
        raise ValueError(f"node {kind!r}: cannot import {pkg}.{exe} ({exc})") from exc
    make = getattr(mod, "component", None)
    if make is None:
        raise ValueError(f"node {kind!r} cannot be composed: {pkg}.{exe} has no component()")
    return make(list(cli_args))


class RaiseAt:
    """FAULT INJECTION (tests only): a callback of ``node`` that raises ``RuntimeError`` at the first
    stamp >= ``t_s`` (simulated time, lockstep). It is the node's loop input where the node has one:
    with the in-process link (SPEC 8.3) a handler of the controller's first sensor topic, ahead of
    the controller's own, so the failure falls inside the plant's callback that hands the sample
    over; otherwise a ``/clock`` subscription of the node in the shared executor."""

    def __init__(self, node, t_s: float) -> None:
        from drillarm_msgs_py import local_link, qos, topics, types

        self.node = node  # so node_support.culprit names this node
        self.t_ns = int(round(t_s * 1e9))
        link = local_link.get()
        axes = getattr(node, "axes", None) if getattr(node, "_link", None) is not None else None
        if link is not None and axes and hasattr(node, "_on_sensor"):
            self.sub = None
            link.subscribe(node, node.resolve_topic_name(topics.sensor(axes[0])), self.on_sample)
            where = "in the sample it is handed in-process"
        else:
            kind = types.kind_of(topics.CLOCK)
            self.sub = node.create_subscription(types.MESSAGE_TYPES[kind], topics.CLOCK, self.on_sample,
                                                qos.for_kind(kind))
            where = "in a /clock callback"
        node.get_logger().warning(f"FAULT INJECTION: this node raises at simulated time {t_s:g} s ({where})")

    def on_sample(self, msg) -> None:
        st = msg.clock if hasattr(msg, "clock") else msg.header.stamp
        ns = st.sec * 1_000_000_000 + st.nanosec
        if ns >= self.t_ns:
            raise RuntimeError(f"FAULT INJECTION: raised at simulated time {ns * 1e-9:.3f} s")


def _with_fault(spec, t_s: float):
    make = spec.make_node

    def make_node(**kw):
        node = make(**kw)
        node._drillarm_fault = RaiseAt(node, t_s)  # kept alive with the node
        return node

    return replace(spec, make_node=make_node)


def _fault_arg(value: str) -> tuple[str, float]:
    name, _, t = value.rpartition("@")
    try:
        t_s = float(t)
    except ValueError:
        t_s = float("nan")
    if not name or not t_s >= 0:
        raise argparse.ArgumentTypeError(f"expected NODE@SECONDS (>= 0), got {value!r}")
    return name, t_s


def main(argv: list[str] | None = None) -> int:
    from drillarm_msgs_py.node_support import run_nodes

    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="compose", description=__doc__.split("\n\n")[0],
                                usage="compose [--grace S] [--no-local-link] [--fault-raise NODE@T] "
                                      "--node PKG/EXE [--ros-args ...] [--node ...]")
    p.add_argument("--grace", type=float, default=0.0,
                   help="s the other nodes keep running after a node failed (not after the plant)")
    p.add_argument("--no-local-link", action="store_true",
                   help="plant and controller talk over DDS only, not through the in-process link")
    p.add_argument("--fault-raise", type=_fault_arg, metavar="NODE@T",
                   help="FAULT INJECTION (tests): node NODE raises at simulated time T s")
    try:
        own, groups = split_argv(argv)
    except ValueError as exc:
        p.error(str(exc))
    args = p.parse_args(own)
    if not groups:
        p.error(f"no node given ({NODE_FLAG} PKG/EXE ...)")
    kinds = {g.kind for g in groups}
    if PLANT in kinds and CONTROLLER in kinds and not args.no_local_link:
        from drillarm_msgs_py import local_link

        local_link.enable()  # before the nodes are built: they look for it in their constructors
    specs = []
    plant_names = set()
    for g in groups:
        try:
            spec = component_of(g.kind, g.cli_args)
        except ValueError as exc:
            p.error(str(exc))
        name = g.node_name or spec.name
        spec = replace(spec, name=name)
        if g.kind == PLANT:
            plant_names.add(name)
        if args.fault_raise is not None and args.fault_raise[0] == name:
            spec = _with_fault(spec, args.fault_raise[1])
        specs.append(spec)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        p.error(f"node names must differ, got {names}")
    if args.fault_raise is not None and args.fault_raise[0] not in names:
        p.error(f"--fault-raise: no node {args.fault_raise[0]!r} (nodes: {', '.join(names)})")
    # the process-wide arguments are empty: each node has its own (a global "-r __node:=" would
    # rename them all)
    return run_nodes(specs, [sys.argv[0]], grace_after=lambda n: 0.0 if n in plant_names else args.grace,
                     process_name="compose")


if __name__ == "__main__":
    sys.exit(main())
