"""Scenario configuration: round trips, built-ins, and errors that name the field."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from wdrmpc.config import (
    BUILTIN_CONFIGS,
    Formulation,
    Method,
    config_from_dict,
    config_to_dict,
    dump_config,
    load_config,
    with_overrides,
)
from wdrmpc.errors import ConfigError


@pytest.mark.parametrize("name", BUILTIN_CONFIGS)
def test_builtin_round_trip(name: str, tmp_path) -> None:
    config = load_config(name)
    assert config.name == name
    assert config_from_dict(config_to_dict(config)) == config
    path = tmp_path / "c.toml"
    dump_config(config, path)
    assert load_config(path) == config


def test_paper_placements() -> None:
    c38 = load_config("paper-38bus")
    assert [g.bus for g in c38.generators] == [2, 6, 12]
    assert [p.bus for p in c38.pv] == [6, 16, 20, 25, 28]
    assert [s.bus for s in c38.stations] == [2]
    assert (c38.time.horizon, c38.time.periods) == (12, 12)
    assert (c38.risk.beta, c38.risk.epsilon, c38.risk.target) == (0.95, "auto", "joint")
    assert (c38.risk.static_samples, c38.risk.dynamic_samples) == (30, 500)
    st = c38.stations[0]
    assert (st.capacity_mwh, st.p_charge_max_mw, st.p_discharge_max_mw) == (0.3, 0.1, 0.1)
    c94 = load_config("paper-94bus")
    assert [g.bus for g in c94.generators] == [2, 6, 10, 12, 19, 20, 26]
    assert [p.bus for p in c94.pv] == [6, 10, 15, 19, 25]
    assert [s.bus for s in c94.stations] == [2, 6]
    assert (c94.time.horizon, c94.time.periods) == (8, 16)


def test_enums_accept_strings() -> None:
    config = with_overrides(load_config(), method="SAA_MPC", formulation="Lipschitz",
                            target="individual", epsilon=0.001)
    assert config.method is Method.SAA_MPC
    assert config.solver.formulation is Formulation.LIPSCHITZ


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"risk": {"betta": 0.9}}, "'betta' in [risk]; did you mean 'beta'"),
        ({"risk": {"beta": 1.0}}, "risk.beta"),
        ({"risk": {"beta": 0.0}}, "risk.beta"),
        ({"risk": {"epsilon": -0.1}}, "risk.epsilon"),
        ({"risk": {"static_samples": 0}}, "risk.static_samples"),
        ({"time": {"horizon": 0}}, "time.horizon"),
        ({"grid": {"v_min_pu": 1.1}}, "grid.v_min_pu"),
        ({"colour": 1}, "unknown key 'colour' in the scenario"),
        ({"method": "mpc-wdr"}, "method = 'mpc-wdr' is not one of"),
        ({"stations": [{"bus": 2, "soc_init_mwh": 0.5}]}, "station at bus 2: soc_init_mwh"),
        ({"stations": [{"capacity_mwh": 0.3}]}, "[[stations]] entry 1"),
        ({"generators": [{"bus": 2, "p_min_mw": 1.0, "p_max_mw": 0.5}]}, "generator at bus 2"),
        ({"pv": [{"bus": 3}, {"bus": 3}]}, "pv: more than one entry at bus [3]"),
        ({"solver": {"formulation": "dual"}}, "solver.formulation"),
        ({"pv": [{"bus": 3, "curtailable": "yes"}]}, "pv at bus 3: curtailable = 'yes'"),
        ({"pv": [{"bus": 3, "curtailment_cost_per_mwh": -1}]},
         "pv at bus 3: curtailment_cost_per_mwh = -1"),
        ({"grid": {"pv_curtailment": 1}}, "grid.pv_curtailment = 1 must be true or false"),
        ({"pv": [{"bus": 3, "control": "firm"}]},
         "pv at bus 3: control = 'firm' must be one of 'share', 'setpoint'"),
        ({"pv": [{"bus": 3, "control": "setpoint", "curtailable": False}]},
         "pv at bus 3: control = 'setpoint' limits the unit's output, so it needs "
         "curtailable = true"),
        ({"pv": [{"bus": 3, "control": "setpoint"}], "grid": {"pv_curtailment": False}},
         "pv at bus 3: control = 'setpoint' limits the unit's output, but "
         "grid.pv_curtailment = false"),
    ],
)
def test_bad_values_name_the_field(data: dict, needle: str) -> None:
    base = {"generators": [{"bus": 2}]}
    base.update(data)
    with pytest.raises(ConfigError) as info:
        config_from_dict(base)
    assert needle in str(info.value)


def test_devices_checked_against_network() -> None:
    config = load_config("paper-38bus")
    config.validate_against(range(1, 39), root_bus=1)
    bad = dataclasses.replace(config, pv=(dataclasses.replace(config.pv[0], bus=99),))
    with pytest.raises(ConfigError, match="pv: bus 99 does not exist"):
        bad.validate_against(range(1, 39), root_bus=1)
    root = dataclasses.replace(config, pv=(dataclasses.replace(config.pv[0], bus=1),))
    with pytest.raises(ConfigError, match="substation"):
        root.validate_against(range(1, 39), root_bus=1)


def test_unknown_config_name_suggests() -> None:
    with pytest.raises(ConfigError, match="paper-38bus"):
        load_config("paper-38")


def test_unknown_override() -> None:
    with pytest.raises(ConfigError, match="unknown key 'betaa'"):
        with_overrides(load_config(), betaa=0.3)


def test_run_without_a_config_is_a_clear_error() -> None:
    import wdrmpc

    with pytest.raises(ConfigError, match="config = None .*give a built-in name"):
        wdrmpc.run(None)  # type: ignore[arg-type]


def test_numpy_values_are_shown_as_plain_numbers() -> None:
    import numpy as np

    with pytest.raises(ConfigError) as info:
        with_overrides(load_config("paper-38bus"), beta=np.float64("nan"))
    assert "risk.beta = nan must be a finite number" in str(info.value)


def test_relative_paths_in_a_toml_are_beside_it(tmp_path, monkeypatch) -> None:
    """A config's case and data files are found beside the TOML, from any folder."""
    import shutil

    from wdrmpc.network import load_network
    from wdrmpc.network._matpower import _resolve

    sub = tmp_path / "project"
    sub.mkdir()
    shutil.copy(_resolve("case33bw")[0], sub / "my-feeder.m")
    (sub / "feeder.toml").write_text(
        'case = "my-feeder.m"\n[[generators]]\nbus = 18\n', encoding="utf-8")
    monkeypatch.chdir(tmp_path)  # not the TOML's folder
    cfg = load_config("project/feeder.toml")
    assert Path(cfg.case) == (sub / "my-feeder.m").resolve()
    assert load_network(cfg.case).n_nodes == 33
    # a MATPOWER package name is left as it is
    (sub / "named.toml").write_text('case = "case69"\n[[generators]]\nbus = 18\n',
                                    encoding="utf-8")
    assert load_config("project/named.toml").case == "case69"


def test_a_phase_is_case_insensitive() -> None:
    from wdrmpc.config import GeneratorConfig, PVConfig, StationConfig

    assert PVConfig(bus=675, rating_mw=0.1, phase="A").phase == "a"
    assert GeneratorConfig(bus=675, phase="ABC").phase == "abc"
    assert StationConfig(bus=675, phase="C").phase == "c"
    with pytest.raises(ConfigError, match="phase = 'd' must be one of a, b, c, abc"):
        PVConfig(bus=675, rating_mw=0.1, phase="d")


def test_a_relative_dss_case_is_read_beside_the_toml(tmp_path: Path) -> None:
    from wdrmpc.config import load_config

    (tmp_path / "feeder.dss").write_text("clear\n")
    body = "[grid]\nsubstation_in_decision_rule = true\n"
    (tmp_path / "my.toml").write_text('case = "dss:feeder.dss"\n' + body)
    cfg = load_config(tmp_path / "my.toml")
    assert cfg.case == f"dss:{(tmp_path / 'feeder.dss').resolve()}"
    (tmp_path / "other.toml").write_text('case = "dss:nowhere.dss"\n' + body)
    assert load_config(tmp_path / "other.toml").case == "dss:nowhere.dss"  # left as written
