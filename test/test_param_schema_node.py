"""plant_node's parameters (its schema groups) and controller_node's tuning keys
``<axis>.<section>.<key>`` over the parameter services (issue 15):
declared from the section schemas (drillarm_control.configs.section_class), so each has a fixed type,
a real description and a range; a wrong type or a value out of range is refused with the reason; and
a ``ros2 param dump`` of a running node loads back (``ros2 param load``, ``--params-file``) with every
value intact.

Real node processes over real DDS; the test's rclpy node calls the parameter services.
"""
from __future__ import annotations

from dataclasses import fields

import pytest
import yaml
from drillarm_control.configs import flatten_axis, load_config, section_class
from drillarm_control.qp_backends import SOLVERS
from drillarm_msgs_py import schema
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rclpy.parameter import parameter_value_to_python

pytestmark = pytest.mark.timeout(600)

NODE = "/controller_node"
READY = r"controller \S+ \(\w+\) on "
GENERIC = "setting (drillarm_control.configs"
"""The one description every tuning key had before issue 15."""


def _tuning_keys(config: str) -> dict[str, tuple[type, str]]:
    """Tuning key -> (section dataclass, field) of a configuration (both axes)."""
    cfg = load_config(config)
    out = {}
    for a in cfg.axes:
        for name in flatten_axis(cfg, a):
            _, sec, key = name.split(".")
            out[name] = (section_class(cfg.kind, sec), key)
    return out


def _start(start_node, config: str, **kw):
    p = start_node("drillarm_control", "controller_node", {"controller": config}, **kw)
    assert p.wait_for_output(READY, 180), p.output()
    return p


@pytest.mark.parametrize("config", ["pltv_mpc", "pid", "adrc"])
def test_every_tuning_key_is_described_with_type_and_range(start_node, graph, config):
    _start(start_node, config)
    keys = _tuning_keys(config)
    listed = graph.list_parameters(NODE)
    assert set(keys) <= set(listed), sorted(set(keys) - set(listed))
    desc = graph.describe_parameters(NODE, sorted(keys))
    numeric = {ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE}
    for name, d in desc.items():
        cls, key = keys[name]
        spec = schema.spec_of(next(f for f in fields(cls) if f.name == key))
        assert GENERIC not in d.description and "SPEC" in d.description and len(d.description) > 30, \
            (name, d.description)
        assert spec.description in d.description and (not spec.unit or spec.unit in d.description), name
        assert not d.dynamic_typing and not d.read_only, name
        assert d.type == schema.descriptor(cls, key).type, (name, d.type)
        if d.type in numeric:
            rng = d.integer_range if d.type == ParameterType.PARAMETER_INTEGER else d.floating_point_range
            assert len(rng) == 1 and (rng[0].from_value, rng[0].to_value) == spec.range, (name, rng)
        elif d.type == ParameterType.PARAMETER_STRING:
            assert d.additional_constraints.startswith("one of: "), name
        else:
            assert d.type == ParameterType.PARAMETER_BOOL, (name, d.type)


def test_every_plant_parameter_is_described_with_type_and_range(start_node, graph):
    """plant_node's parameters come from its schema groups (drillarm_plant.node_settings, SensorParams):
    ``ros2 param describe`` shows each one's description, unit, fixed type, range and read-only flag."""
    from drillarm_plant.node_settings import PlantOverrides, PlantRunSettings, SensorSilenceFault
    from drillarm_plant.sensors import SensorParams

    p = start_node("drillarm_plant", "plant_node", {"scenario": "step_slew", "wait_for_subscribers": 5})
    assert p.wait_for_output(r"waiting for 5 subscriber", 120), p.output()
    groups = {"": PlantRunSettings, "sensors.": SensorParams, "plant.": PlantOverrides,
              "fault.sensor_silence.": SensorSilenceFault}
    keys = {prefix + f.name: (cls, f.name) for prefix, cls in groups.items() for f in fields(cls)}
    listed = graph.list_parameters("/plant_node")
    assert set(keys) <= set(listed), sorted(set(keys) - set(listed))
    desc = graph.describe_parameters("/plant_node", sorted(keys))
    numeric = {ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE}
    for name, d in desc.items():
        cls, key = keys[name]
        spec = schema.spec_of(next(f for f in fields(cls) if f.name == key))
        assert spec.description in d.description and (not spec.unit or spec.unit in d.description), name
        assert not d.dynamic_typing and d.read_only == spec.read_only, name
        assert d.type == schema.descriptor(cls, key).type, (name, d.type)
        if d.type in numeric:
            rng = d.integer_range if d.type == ParameterType.PARAMETER_INTEGER else d.floating_point_range
            assert len(rng) == 1 and (rng[0].from_value, rng[0].to_value) == spec.range, (name, rng)
    # only the run-time settings can change, within their range; anything else is refused
    assert {n for n, d in desc.items() if not d.read_only} == {
        "lockstep_timeout_s", "watchdog_timeout_s", "exit_at_end"}
    res = graph.set_parameters("/plant_node", {"use_sim_time": True})
    assert not res[0].successful and "cannot change at run time" in res[0].reason, res[0].reason
    res = graph.set_parameters("/plant_node", {"lockstep_timeout_s": 5000.0})
    assert not res[0].successful and "lockstep_timeout_s out of range" in res[0].reason, res[0].reason
    res = graph.set_parameters("/plant_node", {"watchdog_timeout_s": 1})  # an int for a double: taken
    assert res[0].successful, res[0].reason
    assert graph.get_parameters("/plant_node", ["watchdog_timeout_s"])["watchdog_timeout_s"] == 1.0


def test_wrong_type_or_out_of_range_set_is_refused_with_the_reason(start_node, graph):
    p = _start(start_node, "pltv_mpc")
    names = ["slew.mpc.Np", "slew.mpc.Q", "slew.mpc.eps_abs", "pitch.eso.w0", "slew.mpc.solver"]
    before = graph.get_parameters(NODE, names)
    for bad, why in (({"slew.mpc.Np": 20.0}, "Wrong parameter type"),
                     ({"slew.mpc.Np": 100000}, "slew.mpc.Np out of range"),
                     ({"slew.mpc.Np": "ten"}, "Wrong parameter type"),
                     ({"slew.mpc.Q": -1.0}, "slew.mpc.Q out of range"),
                     ({"slew.mpc.Q": True}, "Wrong parameter type"),
                     ({"pitch.eso.w0": 0.0}, "w0 must be in (0, "),           # the open lower bound
                     ({"pitch.eso.w0": 1e9}, "pitch.eso.w0 out of range"),
                     ({"slew.mpc.solver": "cplex"}, "solver must be one of " + ", ".join(SOLVERS)),
                     ({"slew.mpc.Nc": 20}, "Nc must be <= Np")):
        (res,) = graph.set_parameters(NODE, bad)
        assert not res.successful and why in res.reason, (bad, res.reason)
    assert graph.get_parameters(NODE, names) == before
    # an int or a number written as a string is taken for a double (ros2 param set / load); types stay
    for good, want in (({"slew.mpc.Q": 3_000_000_000_000}, 3e12), ({"slew.mpc.eps_abs": "1e-07"}, 1e-07)):
        (res,) = graph.set_parameters(NODE, good)
        assert res.successful, (good, res.reason)
        (name,) = good
        got = graph.get_parameters(NODE, [name])[name]
        assert type(got) is float and got == want, (name, got)
    assert type(graph.get_parameters(NODE, ["slew.mpc.Np"])["slew.mpc.Np"]) is int
    assert p.running()


def _nested(flat: dict) -> dict:
    """Flat dotted names -> the nested mapping ``ros2 param dump`` writes."""
    out: dict = {}
    for name, v in flat.items():
        *head, last = name.split(".")
        d = out
        for h in head:
            d = d.setdefault(h, {})
        d[last] = v
    return out


def _load_messages(path) -> list[ParameterMsg]:
    """The SetParameters request of ``ros2 param load <node> <path>`` (ros2param.api 0.32
    parse_parameter_dict / get_parameter_value): each value re-read as ``yaml.safe_load(str(value))``,
    typed from what PyYAML returns (so 1e-07 comes back as the string '1e-07')."""
    body = next(iter(yaml.safe_load(path.read_text()).values()))["ros__parameters"]

    def value_msg(v) -> ParameterValue:
        y = yaml.safe_load(str(v)) if str(v) else ""
        m = ParameterValue()
        if isinstance(y, bool):
            m.type, m.bool_value = ParameterType.PARAMETER_BOOL, y
        elif isinstance(y, int):
            m.type, m.integer_value = ParameterType.PARAMETER_INTEGER, y
        elif isinstance(y, float):
            m.type, m.double_value = ParameterType.PARAMETER_DOUBLE, y
        elif isinstance(y, list) and y and all(isinstance(e, str) for e in y):
            m.type, m.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, y
        elif isinstance(y, list) and all(isinstance(e, int) and not isinstance(e, bool) for e in y):
            m.type, m.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, y
        else:
            m.type, m.string_value = ParameterType.PARAMETER_STRING, str(y)
        return m

    def walk(prefix: str, d: dict):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from walk(f"{prefix}{k}.", v)
            else:
                yield ParameterMsg(name=prefix + k, value=value_msg(v))

    return list(walk("", body))


def _all(graph) -> dict:
    names = graph.list_parameters(NODE)
    return graph.get_parameters(NODE, names)


def _typed(values: dict) -> dict:
    return {k: (type(v).__name__, v) for k, v in values.items()}


def test_dumped_parameters_load_back_intact(start_node, graph, tmp_path):
    p = _start(start_node, "pltv_mpc", tag="dumped")
    dumped = _all(graph)
    assert set(_tuning_keys("pltv_mpc")) <= set(dumped)
    assert dumped["slew.mpc.eps_abs"] == 1e-07 and dumped["slew.standstill.stuck_tol"] == 1e-09
    path = tmp_path / "dump.yaml"
    path.write_text(yaml.safe_dump({NODE: {"ros__parameters": _nested(dumped)}}))
    # (a) ros2 param load into the running node: read-only parameters skipped, every other one taken
    desc = graph.describe_parameters(NODE, sorted(dumped))
    msgs = [m for m in _load_messages(path) if not desc[m.name].read_only]
    assert any(m.value.type == ParameterType.PARAMETER_STRING and m.name == "slew.mpc.eps_abs" for m in msgs)
    # one request, each parameter set on its own (as ros2 param load); the values are the running
    # ones, so no set rebuilds (and so re-initialises) the controllers
    results = graph.set_parameter_msgs(NODE, msgs, timeout_s=300.0)
    refused = {m.name: r.reason for m, r in zip(msgs, results, strict=True) if not r.successful}
    assert not refused, refused
    assert _typed(_all(graph)) == _typed(dumped)
    assert "controllers rebuilt" not in p.output(), p.output()[-2000:]
    # a changed value still rebuilds them
    changed = [m for m in msgs if m.name == "slew.eso.w0"]
    assert changed, sorted(m.name for m in msgs)
    w0 = float(dumped["slew.eso.w0"])
    assert all(r.successful for r in graph.set_parameters(NODE, {"slew.eso.w0": w0 * 1.1}))
    assert p.wait_for_output("controllers rebuilt", 30), p.output()[-2000:]
    assert graph.set_parameters(NODE, {"slew.eso.w0": w0})[0].successful
    assert p.running()
    p.stop()
    # (b) a new controller_node started from the dumped file has every value
    q = start_node("drillarm_control", "controller_node", params_files=[path], tag="from_dump")
    assert q.wait_for_output(READY, 180), q.output()
    assert _typed(_all(graph)) == _typed(dumped)
    assert {parameter_value_to_python(m.value) for m in msgs if m.name == "slew.mpc.eps_abs"} == {"1e-07"}


def test_parameter_file_values_take_the_declared_type(start_node, graph, tmp_path):
    """A hand-written file: 1e-07 (no dot; PyYAML would read a string), a quoted number, an int for a
    double and an integral float for an int are taken as the declared type; a bad value stops the node."""
    path = tmp_path / "hand.yaml"
    path.write_text("/**:\n  ros__parameters:\n    controller: pltv_mpc\n    slew:\n"
                    "      mpc: {eps_abs: 1e-07, eps_rel: '2e-07', Q: 3000000000000, Np: 19.0}\n")
    _start(start_node, "pltv_mpc", params_files=[path])
    got = graph.get_parameters(NODE, ["slew.mpc.eps_abs", "slew.mpc.eps_rel", "slew.mpc.Q", "slew.mpc.Np"])
    assert _typed(got) == _typed({"slew.mpc.eps_abs": 1e-07, "slew.mpc.eps_rel": 2e-07, "slew.mpc.Q": 3e12,
                                  "slew.mpc.Np": 19})
    for bad, why in (({"slew.mpc.Np": 100000}, r"slew\.mpc\.Np: Np must be in \[1, 100\] samples"),
                     ({"slew.mpc.Np": 2.5}, r"slew\.mpc\.Np: Np must be an integer"),
                     ({"pitch.eso.w0": "fast"}, r"pitch\.eso\.w0: w0 must be a number")):
        p = start_node("drillarm_control", "controller_node", {"controller": "pltv_mpc", **bad})
        assert p.wait(180) == 2, p.output()
        assert p.wait_for_output(r"invalid parameters, not starting: .*" + why, 5), p.output()
