"""Configuration files and inheritance (configs.py): `inherits: <base>` with deep merge per axis
section, shipped names and what each one is, bad inheritance chains, the node's flat-parameter path."""

from __future__ import annotations

import pytest
import yaml
from drillarm_control.configs import (
    CONFIG_DIR,
    config_from_parameters,
    flatten_axis,
    list_configs,
    load_config,
    make_controller,
    same_controllers,
)

PAPER_OPTIMUM = {"Np": 10, "Nc": 3, "Q": 2e12, "R": 8e4, "S": 1100.0}  # SPEC 4.2
MPC_TUNED = {"Np", "Nc", "Q", "R", "S", "w0"}


def _flat(cfg) -> dict:
    cfg = load_config(cfg)
    return {k: v for a in cfg.axes for k, v in flatten_axis(cfg, a).items()}


def _diff(a, b) -> dict:
    fa, fb = _flat(a), _flat(b)
    assert fa.keys() == fb.keys()
    return {k: (fa[k], fb[k]) for k in fa if fa[k] != fb[k]}


def _body(name: str) -> dict:
    return yaml.safe_load((CONFIG_DIR / f"{name}.yaml").read_text())["/**"]["ros__parameters"]


def _write(path, body: dict):
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": body}}, sort_keys=False))
    return path


# ---------------------------------------------------------------------------- shipped names
def test_shipped_names_of_the_contract():
    names = list_configs()
    for required in ("pltv_mpc", "pltv_mpc_paper", "ltv_mpc", "pltv_mpc_nofric", "pid", "adrc", "pid_tuned",
                     "adrc_tuned"):
        assert required in names
    assert "pltv_mpc_tuned" not in names  # one PLTV-MPC
    for name in names:
        for axis in ("slew", "pitch"):
            make_controller(axis, name)


def test_pltv_mpc_paper_is_ltv_mpc_with_the_paper_optimum():
    d = _diff("ltv_mpc", "pltv_mpc_paper")
    for axis in ("slew", "pitch"):
        mp = load_config("pltv_mpc_paper").axis(axis).get("mpc")
        assert {k: getattr(mp, k) for k in PAPER_OPTIMUM} == PAPER_OPTIMUM
    assert {k.split(".")[2] for k in d} <= set(PAPER_OPTIMUM) and all(k.split(".")[1] == "mpc" for k in d)
    assert _body("pltv_mpc_paper")["inherits"] == "ltv_mpc"


def test_pltv_mpc_is_ltv_mpc_with_only_tuned_values():
    body = _body("pltv_mpc")
    assert body["inherits"] == "ltv_mpc"
    for axis in ("slew", "pitch"):
        assert set(body[axis]) <= {"mpc", "eso"}
        assert set(body[axis]["mpc"]) | set(body[axis].get("eso", {})) <= MPC_TUNED
    d = _diff("ltv_mpc", "pltv_mpc")
    assert d and all(k.split(".")[2] in MPC_TUNED for k in d)


def test_nofric_is_pltv_mpc_with_exactly_the_friction_model_off():
    assert _body("pltv_mpc_nofric")["inherits"] == "pltv_mpc"
    d = _diff("pltv_mpc", "pltv_mpc_nofric")
    assert d == {"slew.friction.mode": ("reference", "off"), "pitch.friction.mode": ("reference", "off")}


@pytest.mark.parametrize("kind", ["pid", "adrc"])
def test_tuned_baselines_inherit_their_paper_gain_sets(kind):
    assert _body(f"{kind}_tuned")["inherits"] == kind
    d = _diff(kind, f"{kind}_tuned")
    assert d and all(k.split(".")[1] == kind for k in d)


# ---------------------------------------------------------------------------- merge rules
def test_child_overrides_per_key_and_follows_its_base(tmp_path):
    base = {"config_name": "b", "kind": "pid", "slew": {"pid": {"Kp": 1.0, "Ki": 2.0, "Kd": 3.0},
                                                         "deadzone": {"mode": "hard"}},
            "pitch": {"pid": {"Kp": 4.0}}}
    _write(tmp_path / "b.yaml", base)
    child = _write(tmp_path / "c.yaml",
                   {"config_name": "c", "inherits": "b.yaml", "slew": {"pid": {"Ki": 20.0}}})
    cfg = load_config(child)
    assert cfg.name == "c" and cfg.kind == "pid" and cfg.inherits == "b.yaml"
    s = cfg.axis("slew").get("pid")
    assert (s.Kp, s.Ki, s.Kd) == (1.0, 20.0, 3.0)  # one key replaced, the rest of the section kept
    assert cfg.axis("slew").get("deadzone").mode == "hard" and cfg.axis("pitch").get("pid").Kp == 4.0
    # the base changes -> the child follows (a tuned file never goes stale)
    base["slew"]["pid"]["Kd"] = 7.0
    _write(tmp_path / "b.yaml", base)
    assert load_config(child).axis("slew").get("pid").Kd == 7.0
    # two levels, a shipped base by name, an axis only the child has
    grand = _write(tmp_path / "g.yaml", {"inherits": "c.yaml", "pitch": {"pid": {"Kd": 9.0}}})
    g = load_config(grand)
    assert g.name == "g" and g.axis("slew").get("pid").Ki == 20.0 and g.axis("pitch").get("pid").Kd == 9.0
    shipped = load_config(_write(tmp_path / "s.yaml", {"inherits": "pid", "slew": {"pid": {"Kp": 99.0}}}))
    assert _diff("pid", shipped) == {"slew.pid.Kp": (40.0, 99.0)}


def test_bad_inheritance_raises_with_the_reason(tmp_path):
    _write(tmp_path / "a.yaml", {"kind": "pid", "inherits": "b.yaml", "slew": {"pid": {"Kp": 1.0}}})
    _write(tmp_path / "b.yaml", {"kind": "pid", "inherits": "a.yaml", "slew": {"pid": {"Kp": 1.0}}})
    with pytest.raises(ValueError, match=r"cycle: a -> b -> a"):
        load_config(tmp_path / "a.yaml")
    _write(tmp_path / "self.yaml", {"kind": "pid", "inherits": "self.yaml"})
    with pytest.raises(ValueError, match="cycle"):
        load_config(tmp_path / "self.yaml")
    _write(tmp_path / "u.yaml", {"inherits": "no_such_config", "slew": {"pid": {"Kp": 1.0}}})
    with pytest.raises(ValueError, match="unknown base configuration 'no_such_config'"):
        load_config(tmp_path / "u.yaml")
    _write(tmp_path / "m.yaml", {"inherits": "missing.yaml"})
    with pytest.raises(ValueError, match="base configuration file not found"):
        load_config(tmp_path / "m.yaml")
    _write(tmp_path / "k.yaml", {"inherits": "pid", "kind": "adrc"})
    with pytest.raises(ValueError, match="contradicts its base"):
        load_config(tmp_path / "k.yaml")
    _write(tmp_path / "x.yaml", {"inherits": "pid", "slew": {"pid": {"Kq": 1.0}}})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['Kq'\]"):  # merged data is validated as usual
        load_config(tmp_path / "x.yaml")
    # a removed setting (it had no effect) is refused with what to do, not silently taken
    _write(tmp_path / "z.yaml", {"inherits": "pltv_mpc", "slew": {"standstill": {"z4_tau": 0.2}}})
    with pytest.raises(ValueError, match=r"slew\.standstill\.z4_tau: removed: it had no effect"):
        load_config(tmp_path / "z.yaml")
    _write(tmp_path / "n.yaml", {"inherits": "pid", "slew": {"pid": 5}})
    with pytest.raises(ValueError, match="must be a mapping"):
        load_config(tmp_path / "n.yaml")
    _write(tmp_path / "e.yaml", {"inherits": "", "kind": "pid"})
    with pytest.raises(ValueError, match="must name a configuration"):
        load_config(tmp_path / "e.yaml")


def test_flat_parameters_of_an_inheriting_configuration():
    """The node's path: controller_node declares every flat key of the resolved configuration;
    config_from_parameters rebuilds it, also from the file's own keys on top of a base."""
    for name in ("pltv_mpc", "pltv_mpc_nofric", "pid_tuned"):
        cfg = load_config(name)
        back = config_from_parameters(_flat(cfg), cfg.kind, name=name)
        assert back.axes == cfg.axes
    own = {"slew.friction.mode": "off", "pitch.friction.mode": "off"}
    nofric = load_config("pltv_mpc_nofric")
    assert config_from_parameters(own, "eso_mpc", inherits="pltv_mpc").axes == nofric.axes
    assert config_from_parameters({**own, "inherits": "pltv_mpc"}, "eso_mpc").axes == \
        load_config("pltv_mpc_nofric").axes
    with pytest.raises(ValueError, match="contradicts its base"):
        config_from_parameters({"slew.pid.Kp": 1.0}, "pid", inherits="pltv_mpc")


@pytest.mark.parametrize("name", ["pltv_mpc", "pltv_mpc_paper", "pid_tuned", "adrc"])
def test_same_controllers_holds_for_an_unchanged_set_only(name):
    """controller_node keeps its running controllers when a parameter set rebuilds an equal
    configuration (a dump loaded back, a double given as the string '1e-07') and rebuilds them for
    any changed value."""
    cfg = load_config(name)
    flat = _flat(cfg)
    back = config_from_parameters(flat, cfg.kind, name="ros")
    assert same_controllers(back, cfg)  # another name, the same controllers
    key = next(k for k, v in flat.items() if isinstance(v, float) and not isinstance(v, bool) and v != 0)
    as_text = config_from_parameters({**flat, key: repr(flat[key])}, cfg.kind)
    assert same_controllers(as_text, cfg)
    changed = config_from_parameters({**flat, key: flat[key] * 1.5}, cfg.kind)
    assert not same_controllers(changed, cfg), key
    other_kind = load_config("pid_tuned" if cfg.kind != "pid" else "pltv_mpc")
    assert not same_controllers(other_kind, cfg)
