"""Messages of bad input name the field, the file or the element, never an internal."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from wdrmpc.cli import app
from wdrmpc.config import config_from_dict, load_config
from wdrmpc.errors import ConfigError, DataError, NetworkError
from wdrmpc.network import load_network

runner = CliRunner()


def _case33bw() -> str:
    from wdrmpc.network._matpower import _case_dir

    return (_case_dir() / "case33bw.m").read_text()


def _one_line(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize(("cut", "needle"), [
    (1500, "the mpc.bus matrix is not closed by '];' (is the file truncated?)"),
    (3000, "the mpc.branch matrix is not closed by '];' (is the file truncated?)"),
])
def test_a_truncated_matpower_file_says_so(tmp_path, cut, needle) -> None:
    path = tmp_path / "cut.m"
    path.write_text(_case33bw()[:cut])
    with pytest.raises(NetworkError, match="cut: ") as err:
        load_network(str(path))
    assert needle in str(err.value)


def test_a_garbage_matpower_file_says_it_is_not_a_case(tmp_path) -> None:
    path = tmp_path / "garbage.m"
    path.write_text("garbage here %%% [[[\n")
    with pytest.raises(NetworkError, match="not a MATPOWER case file"):
        load_network(str(path))


def test_a_short_branch_row_is_named(tmp_path) -> None:
    text = _case33bw()
    head = text.index("mpc.branch = [")
    first = text.index("\n", head) + 1
    end = text.index("\n", first)
    row = text[first:end].split()
    path = tmp_path / "short.m"
    path.write_text(text[:first] + "\t" + "\t".join(row[:4]) + ";" + text[end:])
    with pytest.raises(NetworkError, match=r"mpc.branch row 1 has 4 columns, the other rows 13"):
        load_network(str(path))


def test_a_folder_given_as_the_case_is_called_a_folder(tmp_path) -> None:
    folder = tmp_path / "feeder.m"
    folder.mkdir()
    with pytest.raises(NetworkError, match="is a folder, not a MATPOWER .m file"):
        load_network(str(folder))


def test_a_json_that_is_not_a_pandapower_net(tmp_path) -> None:
    pytest.importorskip("pandapower")
    path = tmp_path / "notnet.json"
    path.write_text(json.dumps({"a": 1}))
    with pytest.raises(NetworkError, match="notnet.json is not a pandapower net"):
        load_network(str(path))


def test_too_many_training_days_name_the_config_key() -> None:
    from wdrmpc.config import with_overrides
    from wdrmpc.data import from_config

    cfg = with_overrides(load_config("paper-38bus"), static_samples=92)
    with pytest.raises(DataError) as err:
        from_config(cfg, np.random.default_rng(0))
    msg = str(err.value)
    assert msg.startswith("risk.static_samples = 92 training days leaves no test day")
    assert "n_static" not in msg
    assert "data.pv_months" in msg


def test_an_unstable_gain_names_the_station() -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict({"case": "case33bw", "generators": [{"bus": 18}],
                          "stations": [{"bus": 10, "gain": 0.5}]})
    msg = str(err.value)
    assert msg.startswith("station at bus 10: gain = 0.5 does not stabilise")
    assert "(-2, 0)" in msg
    assert "gain[" not in msg


def test_a_missing_bus_is_a_missing_key() -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict({"case": "case33bw", "generators": [{"p_max_mw": 1.0}]})
    assert "missing required key 'bus'" in str(err.value)
    assert "__init__" not in str(err.value)


def _series(path: Path, column: str, values: list[str]) -> None:
    rows = [f"2024-06-01 {h:02d}:00,{v}" for h, v in enumerate(values)]
    path.write_text("\n".join([f"timestamp,{column}", *rows]) + "\n")


def test_a_demand_file_without_a_positive_value_is_named(tmp_path) -> None:
    from wdrmpc.data import from_config

    path = tmp_path / "flat.csv"
    _series(path, "demand", ["0"] * 24)
    cfg = config_from_dict({"case": "case33bw", "generators": [{"bus": 18}],
                            "data": {"demand": str(path)}})
    with pytest.raises(DataError) as err:
        from_config(cfg, np.random.default_rng(0))
    assert f"data.demand = {str(path)!r}: demand profile has no positive value" in str(err.value)


def test_an_infinite_value_is_called_infinite(tmp_path) -> None:
    from wdrmpc.data import from_config

    path = tmp_path / "inf.csv"
    _series(path, "demand", ["1.0"] * 3 + ["inf"] + ["1.0"] * 20)
    cfg = config_from_dict({"case": "case33bw", "generators": [{"bus": 18}],
                            "data": {"demand": str(path)}})
    with pytest.raises(DataError) as err:
        from_config(cfg, np.random.default_rng(0))
    assert "infinite value inf; give a finite number" in str(err.value)
    assert "NaN" not in str(err.value)


def test_a_slot_length_that_does_not_divide_a_day_names_the_section() -> None:
    from wdrmpc.data import from_config

    cfg = config_from_dict({"case": "case33bw", "generators": [{"bus": 18}],
                            "time": {"dt_h": 0.7}})
    with pytest.raises(DataError, match=r"^time\.dt_h = 0\.7 h does not divide a day"):
        from_config(cfg, np.random.default_rng(0))


def test_the_load_scale_search_cap_is_a_lower_bound(tmp_path) -> None:
    gens = "".join(f"[[generators]]\nbus = {b}\np_max_mw = 3\nq_min_mvar = -3\n"
                   f"q_max_mvar = 3\n" for b in (18, 33, 25, 22, 14, 30))
    path = tmp_path / "strong.toml"
    path.write_text('name = "strong"\ncase = "case33bw"\n[time]\nperiods = 2\nhorizon = 2\n'
                    f"[grid]\nload_scale = 0.3\n{gens}")
    res = runner.invoke(app, ["check", str(path)])
    assert res.exit_code == 0, res.output
    assert "largest feasible grid.load_scale: >= 1.2 (configured 0.3)" in _one_line(res.output)


# ---------------------------------------------------------------- silent acceptance
def test_a_negative_ac_scenario_count_is_refused(tmp_path) -> None:
    res = runner.invoke(app, ["run", "--ac-scenarios", "-5", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert "--ac-scenarios -5 must be >= 0" in res.output
    import wdrmpc

    with pytest.raises(ConfigError, match="must be a whole number >= 0"):
        wdrmpc.run("paper-38bus", ac_scenarios=-5, periods=1, horizon=2)


@pytest.mark.parametrize(("kind", "column", "value"), [
    ("demand", "demand", "1.0"), ("pv", "pv_pu", "0.5"), ("price", "price_per_mwh", "40")])
def test_an_extra_column_is_a_named_warning_in_every_series_file(tmp_path, kind, column,
                                                                 value) -> None:
    from wdrmpc.data import read_series

    path = tmp_path / f"{kind}.csv"
    rows = [f"2024-06-01 {h:02d}:00,{value},3" for h in range(24)]
    path.write_text("\n".join([f"timestamp,{column},notes", *rows]) + "\n")
    with pytest.warns(UserWarning, match=r"column\(s\) \['notes'\] are not read"):
        read_series(path, columns=[column], kind=kind)


def test_the_cli_prints_a_warning_without_its_source_line(tmp_path) -> None:
    path = tmp_path / "demand.csv"
    rows = [f"2024-06-01 {h:02d}:00,{1 + h % 5},3" for h in range(24)]
    path.write_text("\n".join(["timestamp,demand,notes", *rows]) + "\n")
    cfg = tmp_path / "s.toml"
    cfg.write_text('name = "s"\ncase = "case33bw"\n[time]\nperiods = 2\nhorizon = 2\n'
                   f'[data]\ndemand = "{path.name}"\n[[generators]]\nbus = 18\n')
    res = runner.invoke(app, ["check", str(cfg)])
    assert f"warning: {path}: column(s) ['notes'] are not read" in _one_line(res.output)
    assert "UserWarning" not in res.output
    assert "warnings.warn" not in res.output


# ---------------------------------------------------------------- docs and help
def test_submodules_are_attributes_without_an_import() -> None:
    import subprocess
    import sys

    code = ("import wdrmpc; r = wdrmpc.preflight.check('paper-38bus', periods=1, horizon=2, "
            "fixes=False); print(r.feasible, wdrmpc.plots.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "wdrmpc.plots"]


@pytest.mark.parametrize("command", ["run", "check", "data"])
def test_the_help_lists_every_builtin(command) -> None:
    from wdrmpc.config import BUILTIN_CONFIGS

    res = runner.invoke(app, [command, "--help"])
    text = "".join(res.output.split())
    for name in BUILTIN_CONFIGS:
        assert name in text, name


def test_the_top_level_help_does_not_cut_the_summaries() -> None:
    res = runner.invoke(app, ["--help"], env={"COLUMNS": "100"})
    assert res.exit_code == 0
    commands = res.output[res.output.index("Commands:"):]
    assert "..." not in commands
    text = _one_line(res.output)
    assert "run Run one closed loop and its out-of-sample evaluation." in text


def test_pv_months_give_the_history_for_a_hundred_training_days(tmp_path) -> None:
    import dataclasses

    from wdrmpc.cli import parse_months
    from wdrmpc.data import from_config

    assert parse_months("4-9") == (4, 5, 6, 7, 8, 9)
    assert parse_months("6,7,8") == (6, 7, 8)
    assert parse_months("4-6, 9") == (4, 5, 6, 9)
    base = load_config("paper-38bus")
    cfg = dataclasses.replace(base, risk=dataclasses.replace(base.risk, static_samples=100),
                              data=dataclasses.replace(base.data, pv_months=parse_months("4-9")))
    data = from_config(cfg, np.random.default_rng(0))
    assert data.pv_errors_train.shape[0] == 100
    assert data.pv_errors_test.shape[0] == 83  # 183 days of April-September
    res = runner.invoke(app, ["run", "--pv-months", "13", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "--pv-months '13': give months 1-12" in res.output
    # the option reaches the data: 100 training days pass the check and the run
    res = runner.invoke(app, ["run", "--pv-months", "4-9", "--static-samples", "100",
                              "--target", "individual", "--epsilon", "0.001", "--periods",
                              "1", "--horizon", "2", "--tests", "50", "--rounds", "1",
                              "--no-ac", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["config"]["data"]["pv_months"] == [4, 5, 6, 7, 8, 9]
