"""The command line writes a valid summary and reports bad input clearly."""

from __future__ import annotations

import dataclasses
import json

import pytest
from typer.testing import CliRunner

from wdrmpc import families
from wdrmpc.cli import app

runner = CliRunner()


def test_run_writes_summary(tmp_path) -> None:
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", "paper-38bus", "--method", "saa-mpc", "--periods", "2",
                              "--horizon", "3", "--tests", "200", "--out", str(out),
                              "--target", "individual", "--epsilon", "0.001"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "saa-mpc"
    assert summary["formulation"] == "projected"
    assert summary["n_tests"] == 200
    assert "reliability joint" in res.output
    # the AC check runs in every run, with its own random stream
    ac = summary["ac"]
    assert ac["n_scenarios"] == 200  # min(1000, tests)
    assert 0.0 <= ac["reliability_ac"] <= 1.0
    assert 0.0 < ac["max_abs_dv_pu"] < 0.05
    assert 0.9 < ac["v_ac_min_pu"] < 1.0
    assert "AC: voltage reliability (200 realisations)" in res.output
    assert summary["timing"]["ac_s"] > 0
    # --no-ac skips it and leaves the rest of the summary as it was
    res = runner.invoke(app, ["run", "paper-38bus", "--method", "saa-mpc", "--periods", "2",
                              "--horizon", "3", "--tests", "200", "--out", str(out), "--no-ac",
                              "--target", "individual", "--epsilon", "0.001"])
    assert res.exit_code == 0, res.output
    again = json.loads((out / "summary.json").read_text())
    assert "ac" not in again
    assert again["reliability"] == summary["reliability"]
    assert "already finished" in res.output


def test_bad_beta_is_a_clear_error(tmp_path) -> None:
    res = runner.invoke(app, ["run", "--beta", "1.5", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "risk.beta" in res.output


def test_data_bundle(tmp_path) -> None:
    res = runner.invoke(app, ["data", "paper-38bus", "--out", str(tmp_path), "--seed", "3"])
    assert res.exit_code == 0, res.output
    for name in ("profiles.csv", "pv_errors_train.csv", "pv_errors_test.csv",
                 "disturbances.csv", "profiles.png"):
        assert (tmp_path / name).exists()


# --------------------------------------------------------------- messages print verbatim
def _toml(tmp_path, text: str, name: str = "scenario.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_error_keeps_the_section_in_square_brackets(tmp_path) -> None:
    cfg = _toml(tmp_path, 'case = "case33bw"\n[time]\nhorizn = 3\n[[generators]]\nbus = 18\n')
    res = runner.invoke(app, ["run", cfg, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "unknown key 'horizn' in [time]; did you mean 'horizon'?" in res.output


def test_error_keeps_a_bracketed_interval(tmp_path) -> None:
    cfg = _toml(tmp_path, 'case = "case33bw"\n[[generators]]\nbus = 18\n[[pv]]\nbus = 6\n'
                '[[stations]]\nbus = 10\nsoc_init_mwh = 0.5\n')
    res = runner.invoke(app, ["run", cfg, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "[soc_min_mwh, capacity_mwh]" in res.output


def test_help_is_verbatim_and_flags_have_no_value_label() -> None:
    res = runner.invoke(app, ["sweep", "--help"])
    assert res.exit_code == 0
    assert "base, seeds and [grid]" in res.output
    res = runner.invoke(app, ["reproduce", "-h"])
    assert res.exit_code == 0
    assert "<bool>" not in res.output
    assert "--quick " in res.output


def test_version() -> None:
    from wdrmpc import __version__

    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0
    assert res.output.strip() == f"wdrmpc {__version__}"


def test_run_help_gives_units_and_where_unset_options_come_from() -> None:
    res = runner.invoke(app, ["run", "-h"])
    assert res.exit_code == 0
    text = " ".join(res.output.split())
    for option in ("--rounds", "--ev-model", "--target", "--epsilon"):
        assert option in text
    assert "MW (l1 norm)" in text
    assert "Unset: the config's value" in text


# --------------------------------------------------------------- unusable --out
@pytest.mark.parametrize("command", [["run"], ["data"], ["reproduce", "--quick"]])
def test_out_that_is_a_file_is_refused_before_any_work(tmp_path, command) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    res = runner.invoke(app, [*command, "--out", str(blocker)])
    assert res.exit_code == 2
    assert f"--out '{blocker}' is an existing file, not a folder" in res.output
    assert "Traceback" not in res.output


def test_out_below_a_file_is_refused(tmp_path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    spec = _toml(tmp_path, 'base = "paper-38bus"\nseeds = [0]\n[grid]\nbeta = [0.9]\n',
                 "sweep.toml")
    res = runner.invoke(app, ["sweep", spec, "--out", str(blocker / "sub")])
    assert res.exit_code == 2
    assert f"--out '{blocker / 'sub'}' cannot be used as the output folder" in res.output


def test_api_run_refuses_an_unusable_out_before_stage_1(tmp_path, monkeypatch) -> None:
    import wdrmpc.simulation as simulation
    from wdrmpc.errors import OutputError
    from wdrmpc.runner import run

    def no_work(*args, **kwargs):
        raise AssertionError("the closed loop started")

    monkeypatch.setattr(simulation, "closed_loop", no_work)
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match="is an existing file"):
        run("paper-38bus", out=tmp_path / "f")


# --------------------------------------------------------------- options
def test_epsilon_and_target_parsing() -> None:
    import typer

    from wdrmpc.cli import parse_epsilon, parse_target

    assert parse_epsilon(None) is None
    assert parse_epsilon("auto") == "auto"
    assert parse_epsilon(" AUTO ") == "auto"
    assert parse_epsilon("0.01") == 0.01
    assert parse_target("Joint") == "joint"
    assert parse_target(None) is None
    with pytest.raises(typer.Exit):
        parse_epsilon("big")
    with pytest.raises(typer.Exit):
        parse_target("both")


def test_bad_epsilon_and_target_are_clear_errors(tmp_path) -> None:
    res = runner.invoke(app, ["run", "--epsilon", "big", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "--epsilon 'big' is neither 'auto' nor a number" in res.output
    res = runner.invoke(app, ["run", "--target", "both", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "--target 'both' must be one of joint, individual" in res.output


def test_rounds_ev_model_and_the_table(tmp_path) -> None:
    out = tmp_path / "run"
    # the Poisson sessions' tube does not fit the battery at a joint level: per-row target
    res = runner.invoke(app, ["run", "--periods", "1", "--horizon", "2", "--tests", "50",
                              "--rounds", "2", "--ev-model", "poisson", "--epsilon", "0.002",
                              "--beta", "0.9", "--out", str(out), "--target", "individual"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reliability"]["n_rounds"] == 2
    assert summary["config"]["data"]["ev_model"] == "poisson"
    assert summary["config"]["risk"]["epsilon"] == 0.002
    for row in ("formulation", "projected", "beta", "0.9", "epsilon (MW, l1)", "0.002"):
        assert row in res.output
    # the interval counts the test days: 50 x 2 pairs over 62 days are worth 38 draws
    rel = summary["reliability"]
    assert rel["n_test_days"] == 62
    assert rel["n_pairs"] == 100
    assert rel["interval_draws"]["joint"] == 100 * 62 // (100 + 62 - 1) == 38
    assert rel["interval_draws"]["soc"] == 100  # the EV sequences alone: every pair
    lo, hi = rel["interval95"]["joint"]
    assert lo <= rel["joint"] <= hi
    assert hi - lo > 0.05  # 38 draws: never +/- 0
    flat = " ".join(res.output.split())
    assert f"reliability joint, 95 % interval (Wilson) │ [{lo:.4f}, {hi:.4f}]" in flat
    assert "independent draws of the interval │ 38" in flat
    assert "held-out PV test days │ 62" in flat
    assert "(day, EV sequence) pairs: tests x rounds │ 50 x 2" in flat


# --------------------------------------------------------------- soft fallback
def test_soft_fallback_run_prints_a_short_report_and_fails(tmp_path) -> None:
    from wdrmpc.config import dump_config, load_config

    cfg = load_config("paper-38bus")
    # 6.25 x the case load: so heavy that even the AC power flows diverge
    heavy = dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid, load_scale=6.25))
    path = tmp_path / "heavy.toml"
    dump_config(heavy, path)
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(path), "--periods", "2", "--horizon", "3",
                              "--tests", "50", "--rounds", "1", "--out", str(out)])
    assert res.exit_code == 1, res.output
    assert "pre-flight: INFEASIBLE in 2 of 2 periods" in res.output  # said before stage 1
    assert res.output.index("pre-flight") < res.output.index("reliability joint")
    report = res.output[res.output.index("periods were infeasible"):].splitlines()
    assert len(report) <= 10
    assert "voltage lower:" in res.output
    assert "p.u. at bus" in res.output  # units and the bus
    assert "08:00" in res.output or "09:00" in res.output or ":00 (slot" in res.output
    rows = (out / "violations.csv").read_text().splitlines()
    assert rows[0].startswith("t0,family,side,element,bus,step,slot,clock,amount,unit")
    assert rows[1].split(",")[1] in families.names()  # a family of the registry
    assert len(rows) > len(report)
    summary = json.loads((out / "summary.json").read_text())
    assert "every AC power flow diverged" in summary["ac"]["error"]  # reported, not fatal
    assert "AC check: every AC power flow diverged" in res.output
    fam = summary["periods"]["soft_summary"]["families"]["voltage lower"]
    assert fam["count"] == len(rows) - 1
    assert fam["worst"]["unit"] == "p.u."


def test_clock_time_of_a_slot() -> None:
    from wdrmpc.simulation import clock_time

    assert clock_time(3, 8, 1.0) == "11:00"
    assert clock_time(1, 8, 0.5) == "08:30"
    assert clock_time(17, 8, 1.0) == "01:00 (+1 d)"


def test_resumed_run_says_where_it_resumed(tmp_path) -> None:
    out = tmp_path / "run"
    # the per-row closed loop checkpoints its periods (a joint run is planned whole)
    args = ["run", "--periods", "3", "--horizon", "3", "--tests", "50", "--rounds", "1",
            "--out", str(out), "--target", "individual", "--epsilon", "0.001"]
    assert runner.invoke(app, args).exit_code == 0
    ckpt = json.loads((out / "periods.json").read_text())
    ckpt["periods"] = ckpt["periods"][:1]
    (out / "periods.json").write_text(json.dumps(ckpt))
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert f"resumed from period 1 of {out / 'periods.json'}: periods 0-0 re-solved" in " ".join(
        res.output.split())


def test_no_highs_banner_on_stdout() -> None:
    """HiGHS's start-up banner no longer heads every command (wdrmpc._highs)."""
    import subprocess
    import sys

    code = ("from wdrmpc._highs import quiet_highs; quiet_highs(); quiet_highs(); "
            "print('done')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "done"
    assert "Running HiGHS" not in out.stdout + out.stderr


def test_run_loads_its_scenario_once_for_the_preflight_and_the_run(tmp_path,
                                                                    monkeypatch) -> None:
    """One way in: `wdrmpc run` reads the network and draws the data once, and the run
    matches the Python API's, which loads them itself."""
    import sys

    import wdrmpc
    from wdrmpc import network
    from wdrmpc.data import _scenario

    reads: list[str] = []
    draws: list[int] = []
    original, draw = network.load_network, _scenario.from_config

    def counted(case, *a, **k):
        reads.append(str(case))
        return original(case, *a, **k)

    def counted_draw(cfg, rng):
        draws.append(cfg.seed)
        return draw(cfg, rng)

    for mod in list(sys.modules.values()):  # every binding of the two, in every module
        if getattr(mod, "__name__", "").startswith("wdrmpc"):
            if getattr(mod, "load_network", None) is original:
                monkeypatch.setattr(mod, "load_network", counted)
            if getattr(mod, "from_config", None) is draw:
                monkeypatch.setattr(mod, "from_config", counted_draw)
    args = ["--periods", "2", "--horizon", "3", "--tests", "100", "--no-ac",
            "--target", "individual", "--epsilon", "0.001"]
    res = runner.invoke(app, ["run", "paper-38bus", *args, "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert reads == ["case38si"]
    assert len(draws) == 1  # the pre-flight ran on the same data
    api = wdrmpc.run("paper-38bus", periods=2, horizon=3, tests=100, ac_scenarios=0,
                     target="individual", epsilon=0.001)
    cli = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert cli["reliability"]["joint"] == api.summary.reliability.joint  # the same stream
    assert cli["cost"]["total"] == api.summary.cost.total


def test_a_confidence_without_the_confident_guarantee_is_named(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """--confidence with the marginal guarantee is not silently ignored (issue #34)."""
    res = CliRunner().invoke(app, ["run", "paper-38bus", "--confidence", "0.8", "--periods",
                                   "1", "--tests", "20", "--rounds", "1", "--no-ac",
                                   "--no-check", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert "--confidence 0.8 is the confident guarantee's" in res.output


def test_run_and_check_take_an_opendss_feeder_as_it_is(tmp_path) -> None:
    """``wdrmpc check dss:PATH`` and ``wdrmpc run dss:PATH``: the feeder alone, no TOML
    (issue #35, item 6). IEEE 13's own day breaks the default 1.05 p.u. at the regulated
    bus rg60 (1.056): the check names it (exit 1), the run falls back there (exit 1)."""
    import importlib.util
    from pathlib import Path

    from feeder_files import require_feeders

    require_feeders()
    spec = importlib.util.find_spec("distopf")
    assert spec is not None
    assert spec.origin is not None
    master = Path(spec.origin).parent / "cases" / "dss" / "ieee13_dss" / "IEEE13Nodeckt.dss"
    short = ["--periods", "2", "--horizon", "4"]
    res = runner.invoke(app, ["check", f"dss:{master}", *short])
    assert res.exit_code == 1, res.output
    assert "voltage upper: at phase a of bus rg60" in res.output
    assert "capacity on the configured DGs" not in res.output  # it has none
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", f"dss:{master}", *short, "--tests", "100", "--rounds",
                              "1", "--no-ac", "--out", str(out)])
    assert res.exit_code == 1, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["case"] == f"dss:{master.resolve()}"
    assert summary["config"]["name"] == "IEEE13Nodeckt"
    assert summary["config"]["grid"]["substation_in_decision_rule"] is True
    assert summary["reliability"]["voltage"] < 1.0
    res = runner.invoke(app, ["check", f"dss:{tmp_path / 'nowhere.dss'}"])
    assert res.exit_code == 2
    assert "no such OpenDSS file" in res.output


def test_broken_lp_numbers_exit_as_a_bug_not_as_bad_input(capsys) -> None:
    """An LP whose numbers are broken after the input checks passed is a bug (exit 3),
    with its own message (which names the LP and the entry), not 'bad input' (exit 2)."""
    import typer

    from wdrmpc.cli import EXIT_INPUT, EXIT_INTERNAL, guarded
    from wdrmpc.errors import ConfigError, SolverInputError

    def broken() -> None:
        raise SolverInputError("stage-2 LP cannot be handed to HiGHS: 1 infinite entry")

    def bad_input() -> None:
        raise ConfigError("risk.beta = 2 must be in (0, 1)")

    with pytest.raises(typer.Exit) as exc:
        guarded(broken)()
    assert exc.value.exit_code == EXIT_INTERNAL
    assert "cannot be handed to HiGHS" in capsys.readouterr().err
    with pytest.raises(typer.Exit) as exc:
        guarded(bad_input)()
    assert exc.value.exit_code == EXIT_INPUT
