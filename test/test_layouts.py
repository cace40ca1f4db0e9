"""Process layouts of the graph (launcher ``--layout``, SPEC 8.1), real nodes over real DDS.

The same lockstep run (bolt_pattern, both axes, noisy sensors, off-nominal plant, load step
at 1 s; shortened) through ``run_graph`` in each layout: ``processes`` (one process per node),
``composed`` (all three in one process and one executor), ``composed_control`` (plant and
controller composed, recorder separate). Asserted:

- each layout's bag gives the offline simulator's valve currents, true and measured
  positions and references bit for bit, and the same SPEC 6 metrics (the analysis' scores);
  the composed layouts hand samples and commands over in-process (SPEC 8.3), and the composed
  layout is run once more with ``--no-local-link`` (the loop over DDS in the process);
- the bags of all layouts hold the same messages (serialized bytes) in the same order per
  topic; only log_time may differ. /diagnostics is left out: it carries wall-clock figures
  (wall time, waiting time, solve times) and the recorder's 1 Hz wall-clock status;
- a node that raises in composed mode (fault injection ``compose --fault-raise``: the
  controller's handler of the samples it is handed in-process raises at a simulated time,
  inside the plant's callback) stops the run with a non-zero exit that
  names the node, and the bag is finalised and readable (rosbags), with every command up to
  the fault and the plant's free run after it.
"""
from __future__ import annotations

import numpy as np
import pytest
import rosgraph
from drillarm_bringup import bag as baglib
from drillarm_bringup.analysis import axis_metrics, load_run
from drillarm_bringup.launcher import LAYOUTS, LaunchError, RunSpec, run_graph
from drillarm_msgs_py import topics
from drillarm_msgs_py.types import axis_of
from drillarm_sim.simulate import simulate
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

pytestmark = [pytest.mark.timeout(900), pytest.mark.graph, pytest.mark.slow]

SCENARIO = "bolt_pattern"
DURATION_S = 1.5
PERIOD_NS = 1_000_000
FAULT_T_S = 0.5


def _spec(out, layout: str, **kw) -> RunSpec:
    # lockstep_timeout_s 30: a loaded machine's stall must not turn the run into a free run
    return RunSpec(scenario=SCENARIO, controller="pltv_mpc", mode="lockstep", out_dir=out, progress=False,
                   layout=layout, plant_params={"duration_s": DURATION_S, "lockstep_timeout_s": 30.0}, **kw)


NO_LINK = "composed --no-local-link"
"""The composed layout with the loop over DDS (compose ``--no-local-link``): both paths of SPEC 8.3."""
RUNS = [*LAYOUTS, NO_LINK]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    out = tmp_path_factory.mktemp("layouts")
    got = {}
    with rosgraph.lease_domain() as lease, pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
        mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        for layout in LAYOUTS:
            got[layout] = run_graph(_spec(out / layout, layout))
        got[NO_LINK] = run_graph(_spec(out / "no_link", "composed", compose_args=["--no-local-link"]))
    return got


@pytest.fixture(scope="module")
def offline():
    return simulate(SCENARIO, "pltv_mpc", duration_s=DURATION_S)


def per_topic(bag):
    """topic -> [(serialized bytes, log_time)] in the bag's order, read with rosbags."""
    out: dict[str, list[tuple[bytes, int]]] = {}
    with RosbagsReader(bag) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((bytes(raw), t))
    return out


def test_default_layouts():
    assert RunSpec(scenario=SCENARIO, mode="lockstep").process_layout == "composed"
    assert RunSpec(scenario=SCENARIO, mode="realtime").process_layout == "processes"
    with pytest.raises(ValueError, match="layout"):
        _ = RunSpec(scenario=SCENARIO, layout="threads").process_layout


@pytest.mark.parametrize("layout", RUNS)
def test_lockstep_bag_equals_the_offline_simulator(bags, offline, layout):
    run = load_run(bags[layout])
    n = int(round(DURATION_S * 1e9 / PERIOD_NS))
    assert set(run.axes) == {"slew", "pitch"}
    for a, ax in run.axes.items():
        tr = offline.axes[a]
        assert ax.t.size == tr.t.size == n
        for name in ("u", "y", "r"):
            got, want = getattr(ax, name), getattr(tr, name)
            diff = np.max(np.abs(got - want))
            assert np.array_equal(got, want), f"{layout} {a}.{name}: max diff {diff:.3g}"
        assert np.ptp(ax.u) > 1e-4  # an active loop, not a trivially equal idle run
        met, _ = axis_metrics(ax, run.period_s)
        assert met == {k: tr.metrics[k] for k in met}, layout


def test_bags_of_all_layouts_hold_the_same_messages(bags):
    ref_layout = "processes"
    ref = per_topic(bags[ref_layout])
    n = int(round(DURATION_S * 1e9 / PERIOD_NS))
    assert len(ref[topics.valve_current("slew")]) == n
    for layout, bag in bags.items():
        got = per_topic(bag)
        assert set(got) == set(ref), layout
        for topic in ref:
            if topic == topics.DIAGNOSTICS:  # wall-clock figures: differ from run to run
                continue
            a = [m for m, _ in got[topic]]
            b = [m for m, _ in ref[topic]]
            if topic == topics.TRAJECTORY or "trajectory_status" in topic:
                # the plant's scenario player sends the scenario to each new subscriber: how often (and so
                # the status's message count) depends on when controller and recorder join; the commands
                # are the same bit for bit (test above), the scenario's messages too
                if topic == topics.TRAJECTORY:
                    assert a and b and a[0] == b[0], (layout, topic, len(a), len(b))
                continue
            assert len(a) == len(b), (layout, topic, len(a), len(b))
            first = next((i for i, (x, y) in enumerate(zip(a, b, strict=True)) if x != y), None)
            assert first is None, f"{layout} vs {ref_layout}: {topic} differs from message {first} on"
            times = [t for _, t in got[topic]]
            assert times == sorted(times), (layout, topic)  # log times ordered per topic


def test_node_exception_in_composed_mode_names_it_and_keeps_the_bag(tmp_path, monkeypatch):
    out = tmp_path / "runs"
    spec = _spec(out, "composed", compose_args=["--fault-raise", f"controller_node@{FAULT_T_S:g}"])
    spec.plant_params["lockstep_timeout_s"] = 1.0  # the plant centres the valves 1 s after the fault
    with rosgraph.lease_domain() as lease:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        with pytest.raises(LaunchError) as err:
            run_graph(spec)
    msg = str(err.value)
    assert "exited with code 1" in msg, msg
    assert "node controller_node failed: RuntimeError: FAULT INJECTION" in msg.splitlines()[1], msg
    bag = out / spec.bag_name
    mcap = baglib.mcap_files(bag)[0]
    assert (bag / "metadata.yaml").is_file() and baglib.is_finished(mcap), "bag not finalised"
    store = get_typestore(Stores.EMPTY)
    cmd: dict[str, list[int]] = {"slew": [], "pitch": []}
    truth_last = {}
    with RosbagsReader(bag) as r:  # independent reader
        for c in r.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        assert sum(c.msgcount for c in r.connections) == r.message_count > 0
        for c, _t, raw in r.messages():
            a = axis_of(c.topic)
            if c.topic in (topics.valve_current("slew"), topics.valve_current("pitch")):
                m = store.deserialize_cdr(raw, c.msgtype)
                cmd[a].append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
            elif a is not None and c.topic == topics.ground_truth(a):
                m = store.deserialize_cdr(raw, c.msgtype)
                truth_last[a] = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
    k_fault = int(round(FAULT_T_S * 1e9 / PERIOD_NS))
    for a, stamps in cmd.items():
        # lockstep: sample k goes out only after every axis answered k - 1, so every sample before
        # the fault's /clock tick was answered; the node is out of the executor after it
        assert set(range(0, k_fault * PERIOD_NS, PERIOD_NS)) <= set(stamps), a
        assert max(stamps) <= k_fault * PERIOD_NS, a
        # plant and recorder kept running (grace period): the free run after the fault is in the bag
        assert truth_last[a] > k_fault * PERIOD_NS, a
