"""Session-wide test settings and the fixtures of the ROS graph tests (see rosgraph.py).

- ``ros_workspace`` (session): fails early with a clear message when the workspace is not sourced.
- ``ros_domain``: a ROS_DOMAIN_ID held exclusively for one test (pool from
  DRILLARM_TEST_DOMAINS, e.g. "10-19", else ROS_DOMAIN_ID, else a random id in 101..200).
- ``graph``: an rclpy node in the test process on that domain.
- ``start_node``: starts a node subprocess on that domain (``ros2 run`` semantics) and
  stops it (SIGINT, then SIGKILL) at teardown; its log lands in the test's tmp_path and is
  printed when the test fails.

Markers (``./test.sh -m "not graph"`` runs the pure-core tests alone, without DDS; README "Quick start"):

- ``graph``: starts ROS 2 nodes over real DDS. Added here to every test that uses the graph
  fixtures, so a new graph test cannot miss it; modules that lease a domain themselves mark it.
- ``realtime``: runs nodes against the wall clock (parametrised ``realtime`` ids are marked
  here). Such a test asserts safety, recovery and bounded error only (docs/SPEC.md 9.2):
  tracking quality that depends on the scheduler is measured by the benchmarks.
- ``slow``: longer than about 30 s on the 2-core machine.
"""
from __future__ import annotations

import os

import pytest
import rosgraph

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("MPLBACKEND", "Agg")

MARKERS = {
    "graph": "starts ROS 2 nodes over real DDS (deselect with -m 'not graph')",
    "realtime": "runs nodes on the wall clock; asserts safety, recovery and bounded error only",
    "slow": "takes longer than about 30 s on the 2-core machine",
}
GRAPH_FIXTURES = {"ros_domain", "graph", "start_node"}


def pytest_configure(config):
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")


SLOW_FIRST = True
"""Run the files with a slow test first: with ``--no-loadscope-reorder`` (./test.sh) pytest-xdist hands
out files in collection order, so a long file started last would leave the other worker idle at the end.
(Without that option xdist reorders the files by their number of tests, and this order is lost.)"""


def pytest_collection_modifyitems(config, items):
    if SLOW_FIRST:
        slow_files = {item.fspath for item in items if item.get_closest_marker("slow") is not None}
        items.sort(key=lambda item: item.fspath not in slow_files)   # stable: the order within stays
    for item in items:
        if GRAPH_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.graph)
        callspec = getattr(item, "callspec", None)
        if "realtime" in item.name or (callspec is not None and "realtime" in callspec.params.values()):
            item.add_marker(pytest.mark.realtime)
        if item.get_closest_marker("realtime") is not None and item.get_closest_marker("graph") is None:
            item.add_marker(pytest.mark.graph)


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)


@pytest.fixture(scope="session")
def ros_workspace():
    """The built workspace must be on AMENT_PREFIX_PATH (``source scripts/bootstrap.sh``)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return get_package_prefix("drillarm_plant")
    except PackageNotFoundError:
        pytest.fail("drillarm packages are not in the ament index: run the tests after "
                    "`source scripts/bootstrap.sh` (or through ./test.sh)")


@pytest.fixture(scope="session")
def shared_sim(tmp_path_factory):
    """``shared_sim(scenario, config, axes=..., duration_s=...)``: an offline run by names, made once per
    session and shared by every file and worker that asks for it (simcache.py)."""
    from simcache import shared_root, shared_simulate

    root = shared_root(tmp_path_factory)
    return lambda scenario, config, **kw: shared_simulate(root, scenario, config, **kw)


@pytest.fixture
def ros_domain(ros_workspace):
    with rosgraph.lease_domain() as lease:
        yield lease.domain_id


@pytest.fixture
def graph(ros_domain):
    g = rosgraph.Graph(ros_domain, name="pytest_graph")
    try:
        yield g
    finally:
        g.close()


@pytest.fixture
def start_node(request, ros_domain, tmp_path):
    procs: list[rosgraph.NodeProcess] = []

    def start(package: str, name: str, params=None, params_files=(), node_name=None, tag: str | None = None,
              **kw) -> rosgraph.NodeProcess:
        tag = tag or f"{name}-{len(procs)}"
        p = rosgraph.NodeProcess(package, name, ros_domain, params=params, params_files=params_files,
                                 node_name=node_name, log_path=tmp_path / f"{tag}.log", **kw)
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stop()
    failed = getattr(request.node, "rep_call", None)
    if failed is not None and failed.failed:
        for p in procs:
            print(f"\n----- {p.log_path.name} (exit {p.returncode}) -----\n{p.output()[-6000:]}")
