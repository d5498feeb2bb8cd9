"""The rolling backtest and the rolling guarantee (docs/backtest.md, FORMULATION 12)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wdrmpc.joint import THETA_BOX, RollingRiskControl, knob_at, knob_candidates, theta_of


# --------------------------------------------------------------------------- the theorem
def _live(rrc: RollingRiskControl, theta: float, losses: list[float], box_holds: bool
          ) -> tuple[list[float], list[float]]:
    """Run the update on a loss sequence; with ``box_holds``, a day at the box has loss 0
    whatever the sequence says (the condition of bound (2))."""
    thetas, lived = [theta], []
    for loss in losses:
        if box_holds and theta >= THETA_BOX:
            loss = 0.0
        lived.append(loss)
        theta = rrc.update(theta, loss)
        thetas.append(theta)
    return thetas, lived


@settings(max_examples=300, deadline=None)
@given(losses=st.lists(st.sampled_from([0.0, 1.0, 0.5, 0.25]), min_size=1, max_size=400),
       theta1=st.floats(0.0, 30.0), step=st.floats(0.05, 8.0),
       beta=st.sampled_from([0.8, 0.9, 0.95, 0.99]))
def test_rolling_bounds_hold_on_every_sequence(losses: list[float], theta1: float,
                                               step: float, beta: float) -> None:
    rrc = RollingRiskControl(beta=beta, step=step)
    thetas, lived = _live(rrc, theta1, losses, box_holds=False)
    share = float(np.mean(lived))
    # (1): an identity of the update, for every sequence whatever the box does
    assert share <= rrc.realised_bound(len(lived), thetas[0], thetas[-1]) + 1e-9
    # (2): fixed in advance, where every day planned at the box holds
    thetas, lived = _live(rrc, theta1, losses, box_holds=True)
    assert float(np.mean(lived)) <= rrc.bound(len(lived), theta1) + 1e-9
    assert max(thetas) <= max(theta1, THETA_BOX + step * beta) + 1e-9


def test_bound_one_is_tight_without_clipping() -> None:
    rrc = RollingRiskControl(beta=0.9, step=1.0)
    thetas, lived = _live(rrc, 10.0, [1.0, 0.0, 0.0, 1.0, 0.0] * 4, box_holds=False)
    assert min(thetas) > 0  # never clipped: (1) holds with equality
    assert rrc.realised_bound(len(lived), thetas[0], thetas[-1]) == pytest.approx(
        float(np.mean(lived)))


def test_update_and_its_refusals() -> None:
    from wdrmpc.errors import ConfigError

    rrc = RollingRiskControl(beta=0.95, step=2.0)
    assert rrc.update(5.0, 1.0) == pytest.approx(5.0 + 2.0 * 0.95)
    assert rrc.update(5.0, 0.0) == pytest.approx(5.0 - 2.0 * 0.05)
    assert rrc.update(0.05, 0.0) == 0.0  # clipped at theta_min
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        rrc.update(1.0, 1.5)
    with pytest.raises(ConfigError, match="--step"):
        RollingRiskControl(beta=0.95, step=0.0)


# --------------------------------------------------------------------------- the knob
def _errors() -> np.ndarray:
    return np.random.default_rng(0).normal(0.0, 0.05, size=(30, 6, 3))


def test_knob_walks_the_ladder_from_least_to_box() -> None:
    xi = _errors()
    _, cands = knob_candidates(xi, 0.95, None)
    assert knob_at(THETA_BOX, xi, 0.95, None)[1].is_box
    assert knob_at(THETA_BOX + 3.0, xi, 0.95, None)[1].is_box
    for j in range(1, 22):  # the ladder's points below the box, top to 2^-10 of it
        got = knob_at(theta_of(j), xi, 0.95, None)[1]
        assert got.level == cands[j].level
        assert got.epsilon == pytest.approx(cands[j].epsilon, rel=1e-12)
    radii = [knob_at(t, xi, 0.95, None)[1].epsilon for t in np.linspace(0, 20.9, 50)]
    assert np.all(np.diff(radii) >= 0)  # more conservative as theta grows
    assert theta_of(0) == THETA_BOX


def test_knob_moves_the_level_at_a_fixed_radius() -> None:
    xi = _errors()
    _, cands = knob_candidates(xi, 0.9, 0.002)
    for j in range(1, 22):
        got = knob_at(theta_of(j), xi, 0.9, 0.002)[1]
        assert got.level == pytest.approx(cands[j].level, rel=1e-12)
        assert got.epsilon == 0.002


# --------------------------------------------------------------------------- the days
@pytest.fixture(scope="module")
def scenario():  # type: ignore[no-untyped-def]
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import load_scenario

    return load_scenario(with_overrides(load_config("paper-38bus"), periods=4, horizon=4,
                                        dynamic_samples=60))


@pytest.fixture(scope="module")
def history(scenario):  # type: ignore[no-untyped-def]
    from wdrmpc.data import dated_history

    return dated_history(scenario.config)


def test_a_day_reads_nothing_of_itself_or_later(scenario, history) -> None:  # type: ignore[no-untyped-def]
    from wdrmpc.data import day_scenario

    d = history.day("2025-05-10")
    lived = day_scenario(scenario.config, history, d, 30)
    later = np.array(history.pv_pu, copy=True)
    later[d:] = np.random.default_rng(1).uniform(0, 1, size=later[d:].shape)
    other = dataclasses.replace(history, pv_pu=later)
    moved = day_scenario(scenario.config, other, d, 30)
    for name in ("pv_forecast_mw", "pv_errors_train", "disturbances_train",
                 "ev_demand_pred_mw", "demand_multiplier", "price_per_mwh"):
        np.testing.assert_array_equal(getattr(lived.data, name), getattr(moved.data, name))
    np.testing.assert_array_equal(lived.data.pv_error_support[1], moved.data.pv_error_support[1])
    assert not np.array_equal(lived.pv_errors, moved.pv_errors)  # the day itself did change
    np.testing.assert_array_equal(lived.window, np.arange(d - 30, d))


@pytest.mark.parametrize("plan", ["rolling", "marginal"])
def test_planning_never_reads_the_day_it_plans(scenario, history, plan: str) -> None:  # type: ignore[no-untyped-def]
    from wdrmpc.backtest import BacktestSettings, plan_config
    from wdrmpc.data import Scenario, day_scenario
    from wdrmpc.runner import run

    cfg = plan_config(scenario.config, plan, BacktestSettings(ev_draws=20))
    lived = day_scenario(cfg, history, history.day("2025-07-02"), 30)
    loops = []
    for test in (lived.data.pv_errors_test, -5.0 * lived.data.pv_errors_test + 0.3):
        data = dataclasses.replace(lived.data, pv_errors_test=test)
        day = Scenario(config=cfg, network=scenario.network, data=data,
                       rng_state=np.random.default_rng(0).bit_generator.state)
        loops.append(run(day, ac_scenarios=0, knob=8.0 if plan == "rolling" else None).loop)
    for name in ("pg", "alpha", "p0", "pb", "soc"):
        np.testing.assert_array_equal(getattr(loops[0], name), getattr(loops[1], name))


def test_realised_day_agrees_with_the_joint_check(scenario, history) -> None:  # type: ignore[no-untyped-def]
    from wdrmpc.config import with_overrides
    from wdrmpc.data import day_scenario
    from wdrmpc.evaluation import joint_failures, realised_day
    from wdrmpc.simulation import closed_loop

    cfg = with_overrides(scenario.config, target="individual", epsilon=0.001)
    lived = day_scenario(cfg, history, history.day("2025-07-02"), 30)
    loop = closed_loop(cfg, scenario.network, lived.data)
    rng = np.random.default_rng(4)
    w = lived.data.disturbance_model.sample(rng, 12)
    xi = lived.pv_errors[None] * rng.uniform(0.0, 3.0, size=(12, 1, 1))
    bad = joint_failures(loop, w, xi)
    for i in range(12):
        day = realised_day(loop, w[i], xi[i])
        assert day.held == (not bad[i])
        assert day.violation_slots.any() == bool(bad[i])
        assert day.cost["total"] == pytest.approx(sum(v for k, v in day.cost.items()
                                                      if k != "total"))


def test_a_killed_backtest_resumes_to_the_same_days(scenario, history, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from wdrmpc.backtest import DAYS_FILE, BacktestSettings, run_plan

    s = BacktestSettings(window=25, start="2025-04-01", end="2025-04-05", ev_draws=20,
                         theta_start=6.0)
    whole = run_plan(scenario, history, "rolling", s, folder=tmp_path / "a")
    assert len(whole.records) == 5
    assert whole.resumed_at == 0
    part = tmp_path / "b"
    run_plan(scenario, history, "rolling", dataclasses.replace(s, end="2025-04-02"),
             folder=part)
    lines = (part / DAYS_FILE).read_text().splitlines()
    (part / DAYS_FILE).write_text("\n".join(lines) + "\n" + lines[-1][:40])  # a torn line
    again = run_plan(scenario, history, "rolling", s, folder=part)
    assert again.resumed_at == 2
    def same(r: dict) -> str:  # type: ignore[type-arg]  # NaN-aware: as written to the file
        return json.dumps({k: v for k, v in r.items() if k != "time_s"}, sort_keys=True)

    assert [same(r) for r in again.records] == [same(r) for r in whole.records]
    # the file was mended: read again, every day is whole and nothing is recomputed
    third = run_plan(scenario, history, "rolling", s, folder=part)
    assert third.resumed_at == 5
    assert [same(r) for r in third.records] == [same(r) for r in whole.records]
    assert all(json.loads(x) for x in (part / DAYS_FILE).read_text().splitlines())
    # the knob moved by the realised days only
    for a, b in zip(whole.records, whole.records[1:], strict=False):
        assert b["theta"] == a["theta_next"]
        assert a["theta_next"] == pytest.approx(
            max(0.0, a["theta"] + 2.0 * ((0.0 if a["held"] else 1.0) - 0.05)))


def test_another_backtests_folder_is_refused(scenario, history, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from wdrmpc.backtest import BacktestSettings, run_plan
    from wdrmpc.errors import ConfigError

    s = BacktestSettings(window=25, start="2025-04-01", end="2025-04-01", ev_draws=10,
                         theta_start=6.0)
    run_plan(scenario, history, "rolling", s, folder=tmp_path)
    with pytest.raises(ConfigError, match="another backtest \\(window differ\\)"):
        run_plan(scenario, history, "rolling", dataclasses.replace(s, window=26),
                 folder=tmp_path)
    with pytest.raises(ConfigError, match="step differ"):
        run_plan(scenario, history, "rolling", dataclasses.replace(s, step=3.0),
                 folder=tmp_path)
    # the rolling plan's settings are not the other plans': their days stand
    run_plan(scenario, history, "box", s, folder=tmp_path / "box")
    again = run_plan(scenario, history, "box", dataclasses.replace(s, step=3.0),
                     folder=tmp_path / "box")
    assert again.resumed_at == 1


def test_a_confident_day_is_lived_against_its_own_forecast(scenario, history) -> None:  # type: ignore[no-untyped-def]
    """A confident plan is planned on its fit days (another forecast than the window's):
    its day is judged on the day's own PV all the same."""
    from wdrmpc.backtest import BacktestSettings, plan_config, run_plan
    from wdrmpc.config import with_overrides
    from wdrmpc.data import Scenario, day_scenario
    from wdrmpc.evaluation import realised_day
    from wdrmpc.runner import run

    sc = Scenario(config=with_overrides(scenario.config, beta=0.7, dynamic_samples=200),
                  network=scenario.network, data=scenario.data, rng_state=scenario.rng_state)
    s = BacktestSettings(window=60, start="2025-07-02", end="2025-07-02", ev_draws=10,
                         plans=("confident",))
    cfg = plan_config(sc.config, "confident", s)
    lived = day_scenario(cfg, history, history.day("2025-07-02"), 60)
    day = Scenario(config=cfg, network=sc.network, data=lived.data,
                   rng_state=lived.evaluation_rng(cfg.seed).bit_generator.state)
    res = run(day, ac_scenarios=0)
    assert res.data is not lived.data  # planned on the fit days
    assert not np.array_equal(res.data.pv_forecast_mw, lived.data.pv_forecast_mw)
    actual = lived.data.pv_forecast_mw + lived.pv_errors
    want = realised_day(res.loop, lived.disturbance, actual - res.data.pv_forecast_mw)
    rec = run_plan(sc, history, "confident", s).records[0]
    assert rec["realised_cost"] == pytest.approx(want.cost["total"], rel=1e-12)
    assert rec["held"] == want.held


def test_span_errors_name_the_dates(scenario, history) -> None:  # type: ignore[no-untyped-def]
    from wdrmpc.backtest import BacktestSettings, span_of
    from wdrmpc.errors import DataError

    assert span_of(history, BacktestSettings(window=30)) == (30, 364)
    with pytest.raises(DataError, match="2025-01-31 or later"):
        span_of(history, BacktestSettings(window=30, start="2025-01-10"))
    with pytest.raises(DataError, match="2026-01-05"):
        span_of(history, BacktestSettings(window=30, end="2026-01-05"))


def test_rolling_needs_the_backtest(scenario) -> None:  # type: ignore[no-untyped-def]
    from wdrmpc.config import with_overrides
    from wdrmpc.data import Scenario
    from wdrmpc.errors import ConfigError
    from wdrmpc.runner import run

    cfg = with_overrides(scenario.config, guarantee="rolling")
    sc = Scenario(config=cfg, network=scenario.network, data=scenario.data,
                  rng_state=scenario.rng_state)
    with pytest.raises(ConfigError, match="wdrmpc backtest"):
        run(sc, ac_scenarios=0)
    with pytest.raises(ConfigError, match="rolling guarantee"):
        run(scenario, ac_scenarios=0, knob=3.0)
    from typer.testing import CliRunner

    from wdrmpc.cli import app

    res = CliRunner().invoke(app, ["run", "paper-38bus", "--guarantee", "rolling", "--no-ac"])
    assert res.exit_code == 2
    assert "wdrmpc backtest" in res.output
    assert "periods" not in res.output  # refused before any work


def test_cli_backtest_writes_its_tables(tmp_path) -> None:
    from typer.testing import CliRunner

    from wdrmpc.cli import app

    out = tmp_path / "bt"
    res = CliRunner().invoke(app, [
        "backtest", "paper-38bus", "--window", "25", "--start", "2025-09-01", "--end",
        "2025-09-03", "--plans", "rolling,per-row,box", "--ev-draws", "10",
        "--theta-start", "5", "--out", str(out), "--no-progress"])
    assert res.exit_code in (0, 1), res.output  # 1: the box falls back to the soft problem
    summary = json.loads((out / "backtest.json").read_text())
    assert summary["span"] == ["2025-09-01", "2025-09-03"]
    assert set(summary["plans"]) == {"rolling", "per-row", "box"}
    assert summary["plans"]["rolling"]["days"] == 3
    lo, hi = summary["plans"]["rolling"]["ci95"]
    assert 0.0 <= lo <= summary["plans"]["rolling"]["share_held"] <= hi <= 1.0
    for name in ("comparison.csv", "monthly_reliability.png", "knob.png", "report.html",
                 "rolling/days.csv", "rolling/monthly.csv", "box/days.parquet"):
        assert (out / name).is_file(), name
    assert "bound (1)" in res.output
    bad = CliRunner().invoke(app, ["backtest", "paper-38bus", "--start", "2025-01-05",
                                   "--out", str(tmp_path / "x"), "--no-progress"])
    assert bad.exit_code == 2
    assert "2025-01-31 or later" in bad.output
    assert math.isfinite(summary["plans"]["rolling"]["bounds"]["bound_realised"])


def test_a_stride_plans_every_kth_day_and_not_the_rolling_plan(scenario, history) -> None:  # type: ignore[no-untyped-def]
    from wdrmpc.backtest import BacktestSettings, run_plan
    from wdrmpc.errors import ConfigError

    s = BacktestSettings(window=25, start="2025-04-01", end="2025-04-07", ev_draws=10,
                         plans=("per-row",), stride=3)
    rec = run_plan(scenario, history, "per-row", s)
    assert [r["date"] for r in rec.records] == ["2025-04-01", "2025-04-04", "2025-04-07"]
    with pytest.raises(ConfigError, match="learns from every realised day"):
        BacktestSettings(plans=("rolling", "box"), stride=2)


@pytest.mark.slow
def test_a_month_end_to_end_killed_and_resumed(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``wdrmpc backtest`` over a month, interrupted by Ctrl-C and rerun, gives the days of
    an uninterrupted run (every record but its time), and its bounds hold."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    exe = Path(sys.executable).parent / "wdrmpc"
    args = ["backtest", "paper-38bus", "--start", "2025-07-01", "--end", "2025-07-31",
            "--plans", "rolling,per-row", "--ev-draws", "20", "--no-progress"]
    whole = subprocess.run([str(exe), *args, "--out", str(tmp_path / "a")],
                           capture_output=True, text=True, check=False)
    assert whole.returncode in (0, 1), whole.stderr
    out = tmp_path / "b"
    # SIGINT back to its default in the child: a shell's background job (as the test run
    # itself may be) passes it on ignored, and Ctrl-C would then not reach the command
    proc = subprocess.Popen([str(exe), *args, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 300
    days = out / "rolling" / "days.jsonl"
    while time.time() < deadline and (not days.is_file()
                                      or len(days.read_text().splitlines()) < 8):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "rerun the same command to resume" in err
    again = subprocess.run([str(exe), *args, "--out", str(out)], capture_output=True,
                           text=True, check=False)
    assert again.returncode == whole.returncode, again.stderr
    for plan in ("rolling", "per-row"):
        a = [json.loads(x) for x in (tmp_path / "a" / plan / "days.jsonl").read_text()
             .splitlines()[1:]]
        b = [json.loads(x) for x in (out / plan / "days.jsonl").read_text().splitlines()[1:]]
        assert len(a) == len(b) == 31
        for ra, rb in zip(a, b, strict=True):
            ra.pop("time_s")
            rb.pop("time_s")
            assert json.dumps(ra, sort_keys=True) == json.dumps(rb, sort_keys=True)
    summary = json.loads((out / "backtest.json").read_text())
    bounds = summary["plans"]["rolling"]["bounds"]
    assert bounds["share_violated"] <= bounds["bound_realised"] + 1e-12


def test_a_dated_ev_file_gives_each_day_its_prediction(scenario, history, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import pandas as pd

    from wdrmpc.data import day_scenario
    from wdrmpc.errors import DataError

    stamps = pd.date_range("2025-01-01", "2025-12-31 23:00", freq="h")
    level = 0.05 + 0.001 * stamps.dayofyear.to_numpy()  # a different level every day
    path = tmp_path / "ev.csv"
    pd.DataFrame({"timestamp": stamps, "ev_demand_mw_0": level}).to_csv(path, index=False)
    cfg = dataclasses.replace(scenario.config, data=dataclasses.replace(
        scenario.config.data, ev_csv=str(path)))
    d = history.day("2025-05-10")
    lived = day_scenario(cfg, history, d, 30)
    np.testing.assert_allclose(lived.data.ev_demand_pred_mw[:, 0], 0.05 + 0.001 * 130)
    lo, hi = lived.data.disturbance_model.support()
    assert np.all(lo <= lived.disturbance)
    assert np.all(lived.disturbance <= hi)
    pd.DataFrame({"timestamp": stamps[:24 * 100], "ev_demand_mw_0": level[:24 * 100]}).to_csv(
        tmp_path / "short.csv", index=False)
    short = dataclasses.replace(cfg, data=dataclasses.replace(
        cfg.data, ev_csv=str(tmp_path / "short.csv")))
    with pytest.raises(DataError, match="2025-04-11"):
        day_scenario(short, history, d, 30)
