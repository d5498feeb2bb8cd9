"""The pre-flight check (``wdrmpc check``) and the user guide's minimal example."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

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
