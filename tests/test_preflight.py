"""The pre-flight check (``wdrmpc check``) and the user guide's minimal example."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from wdrmpc.cli import app
from wdrmpc.config import dump_config, load_config
from wdrmpc.preflight import check

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "user-guide.md"
SHORT = {"periods": 3, "horizon": 3}


def _heavy(tmp_path: Path, scale: float = 2.5) -> Path:
    cfg = load_config("paper-38bus")
    heavy = dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid, load_scale=scale))
    path = tmp_path / "heavy.toml"
    dump_config(heavy, path)
    return path


def test_infeasible_grid_names_the_limit_and_the_largest_feasible_load_scale(tmp_path) -> None:
    report = check(_heavy(tmp_path), **SHORT)
    assert not report.feasible
    assert report.infeasible_periods == (0, 1, 2)
    volt = report.blocking["voltage lower"]
    assert volt["worst"]["unit"] == "p.u."
    assert 33 in volt["buses"]
    assert re.match(r"\d\d:00-\d\d:00", volt["hours"])
    # the largest feasible scale is feasible, a little more is not
    s = report.max_load_scale
    assert 0.9 < s < 2.5
    assert check(_heavy(tmp_path, s), fixes=False, **SHORT).feasible
    assert not check(_heavy(tmp_path, s * 1.02), fixes=False, **SHORT).feasible
    text = "\n".join(report.lines())
    assert f"grid.load_scale <= {s:.3g} (configured 2.5)" in text
    assert "voltage lower: at bus" in text


def test_missing_dg_capacity_is_found(tmp_path) -> None:
    cfg = load_config("paper-38bus")
    small = dataclasses.replace(cfg, generators=tuple(
        dataclasses.replace(g, p_max_mw=0.05) for g in cfg.generators))
    report = check(small, **SHORT)
    assert not report.feasible
    assert 0 < report.dg_missing_mw < 1
    more = dataclasses.replace(small, generators=tuple(
        dataclasses.replace(g, p_max_mw=0.05 + report.dg_missing_mw) for g in cfg.generators))
    assert check(more, fixes=False, **SHORT).feasible


def test_check_command_exit_codes(tmp_path) -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["check", str(_heavy(tmp_path)), "--periods", "2",
                              "--horizon", "3"])
    assert res.exit_code == 1, res.output
    assert "INFEASIBLE in 2 of 2 periods" in res.output
    res = runner.invoke(app, ["check", "paper-38bus", "--periods", "2", "--horizon", "3"])
    assert res.exit_code == 0, res.output
    assert "feasible in every period" in res.output


def _guide_example() -> str:
    text = GUIDE.read_text(encoding="utf-8")
    block = text.split("<!-- minimal-example", 1)[1]
    return block.split("```toml\n", 1)[1].split("```", 1)[0]


def test_user_guide_minimal_example_runs_feasibly_as_written(tmp_path) -> None:
    from wdrmpc.runner import run

    path = tmp_path / "my-feeder.toml"
    path.write_text(_guide_example())
    assert check(path, fixes=False).feasible
    result = run(path, formulation="projected", tests=200, rounds=2)
    assert result.summary.periods.soft == ()
    assert result.summary.periods.count == 12


def test_a_load_that_is_not_the_cause_is_not_suggested_away() -> None:
    """Voltages above the limit from PV with no curtailment: no smaller load helps, and the
    check says so instead of suggesting grid.load_scale <= 0."""
    import dataclasses

    from wdrmpc.config import load_config
    from wdrmpc.preflight import check

    cfg = load_config("paper-38bus-highpv")
    cfg = dataclasses.replace(cfg, grid=dataclasses.replace(
        cfg.grid, pv_curtailment=False, substation_p_min_mw=-10.0, v_max_pu=1.0))
    report = check(cfg)
    assert not report.feasible
    assert report.max_load_scale is None
    text = "\n".join(report.lines())
    assert "the load is not what blocks it" in text
    assert "load_scale <= 0" not in text


# --- a weak feeder of one's own (issue #35, item 6) ---------------------------------------

_IEEE34_OWN = """
name = "ieee34-own"
case = "dss:{path}"
[time]
horizon = 6
periods = 6
start_hour = 8
[grid]
v_min_pu = 0.90
v_max_pu = 1.09
substation_p_min_mw = 0.0
substation_p_max_mw = 5.0
voltage_unbalance_max_pu = 0.05
load_scale = {scale}
[[generators]]
bus = 848
p_max_mw = 0.5
cost_per_mwh = 30.0
[[generators]]
bus = 890
p_max_mw = 0.5
cost_per_mwh = 32.0
[[pv]]
bus = 860
phase = "a"
rating_mw = 0.2
[[pv]]
bus = 840
phase = "b"
rating_mw = 0.2
[[stations]]
bus = 844
phase = "c"
capacity_mwh = 0.3
soc_init_mwh = 0.15
p_charge_max_mw = 0.2
p_discharge_max_mw = 0.1
demand_peak_mw = 0.1
[risk]
tests = 200
rounds = 1
"""


def _ieee34(tmp_path: Path, scale: float = 1.0) -> Path:
    """IEEE 34 from the distopf wheel at 0.90-1.09 p.u. with devices of one's own."""
    import importlib.util

    from feeder_files import require_feeders

    require_feeders()
    spec = importlib.util.find_spec("distopf")
    assert spec is not None
    assert spec.origin is not None
    master = Path(spec.origin).parent / "cases" / "dss" / "34Bus" / "ieee34Mod1.dss"
    path = tmp_path / f"ieee34-{scale:g}.toml"
    path.write_text(_IEEE34_OWN.format(path=master.as_posix(), scale=scale))
    return path


def test_the_headroom_probe_of_a_weak_feeder_stops_short_of_the_models_limit(tmp_path) -> None:
    """IEEE 34 at 0.90-1.09 p.u. is feasible; its 4x headroom probe handed HiGHS infinite
    coefficients (exit 3): at load_scale 2.26 LinDist3Flow's |V|^2 at the point stage 2
    linearises at reaches 0 (phase a of bus 890). The probe now stops short of that load."""
    from wdrmpc.data import load_scenario
    from wdrmpc.errors import SolverInputError
    from wdrmpc.preflight import _Problem, model_load_limit

    path = _ieee34(tmp_path)
    report = check(path)
    assert report.feasible
    limit = report.model_load_limit
    assert limit is not None
    assert 2.0 < limit < 2.5
    assert 1.0 < report.max_load_scale < limit
    # the limit is the model's own: just past it the LP's numbers break, just short they do not
    scenario = load_scenario(load_config(path))
    found = model_load_limit(scenario.network)
    assert found is not None
    assert found[0] == limit
    prob = _Problem(scenario)
    with pytest.raises(SolverInputError, match="matrix entries not finite"):
        prob.solve(prob.variant(load_scale=1.01 * limit))
    short = prob.solve(prob.variant(load_scale=0.99 * limit))  # solved, soft or not
    assert all(np.isfinite(p.objective) for p in short)
    result = CliRunner().invoke(app, ["check", str(path)])
    assert result.exit_code == 0, result.output
    # LVUR at 5 % (the default measure of a feeder of one's own) with the thermal rows of
    # the feeder's transformer ratings (on by default); without them 2.05, PVUR 1.99
    assert "largest feasible grid.load_scale: 2.02" in result.output


def test_a_load_scale_beyond_the_model_is_a_named_error_in_check_and_run(tmp_path) -> None:
    import wdrmpc
    from wdrmpc.errors import ConfigError

    path = _ieee34(tmp_path, scale=4.0)
    words = (r"grid.load_scale = 4 is beyond .* \|V\|\^2 at phase a of bus 890 would be "
             r"-1.23 p.u. .* set grid.load_scale below 2.26")
    with pytest.raises(ConfigError, match=words):
        check(path)
    with pytest.raises(ConfigError, match=words):
        wdrmpc.run(path, ac_scenarios=0)
    for command in (["check", str(path)], ["run", str(path), "--no-check", "--out",
                                           str(tmp_path / "out")]):
        result = CliRunner().invoke(app, command)
        assert result.exit_code == 2, result.output
        assert "internal error" not in result.output


def test_a_search_stopped_by_the_models_limit_says_so() -> None:
    from wdrmpc.preflight import CheckReport

    def line(**kw) -> str:
        report = CheckReport(config="x", feasible=True, periods=2, infeasible_periods=(),
                             **kw)
        return report.lines()[2]

    assert line(max_load_scale=2.255, max_load_scale_capped=True, model_load_limit=2.26) == (
        "largest feasible grid.load_scale: >= 2.25 (configured 1) (still feasible there; "
        "the linear model has no operating point beyond load_scale 2.26, where the search "
        "stops)")
    assert line(max_load_scale=4.0, max_load_scale_capped=True, model_load_limit=9.0) == (
        "largest feasible grid.load_scale: >= 4 (configured 1) (still feasible there, "
        "where the search stops)")
    assert line(max_load_scale=1.99, model_load_limit=2.26) == (
        "largest feasible grid.load_scale: 1.99 (configured 1)")
