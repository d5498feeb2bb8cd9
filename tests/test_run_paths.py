"""What a new user meets on the run path: grids without PV, output folders, exit codes."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from wdrmpc.cli import app

runner = CliRunner()

NO_PV = """\
name = "no-pv"
case = "case33bw"

[time]
start_hour = 8
periods = 3
horizon = 3

[grid]
voltage_margin_pu = 0.006

[[generators]]
bus = 18

[[generators]]
bus = 33

[[stations]]
bus = 10

[risk]
target = "joint"
epsilon = "auto"
"""


@pytest.mark.parametrize("epsilon", ["auto", "0.001", "0"])
def test_a_grid_without_pv_runs_under_the_joint_target(tmp_path, epsilon) -> None:
    cfg = tmp_path / "no-pv.toml"
    cfg.write_text(NO_PV)
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(cfg), "--tests", "100", "--rounds", "1", "--no-ac",
                              "--epsilon", epsilon, "--out", str(out)])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["risk"]["target"] == "joint"
    assert summary["periods"]["count"] == 3
    assert 0.0 <= summary["reliability"]["joint"] <= 1.0
    assert (out / "trajectories.nc").exists()


# ---------------------------------------------------------------- exit codes
SHORT = ["--periods", "2", "--horizon", "3", "--tests", "50", "--rounds", "1", "--no-ac",
         "--no-check"]


@pytest.mark.parametrize(("args", "needle"), [
    (["--seed", "99999999999999999999999"], "seed = 99999999999999999999999 must be below"),
    (["--static-samples", "1"], "risk.static_samples = 1"),
])
def test_bad_input_that_used_to_crash_is_exit_2(tmp_path, args, needle) -> None:
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", *SHORT, *args, "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert needle in res.output
    assert not (out / "summary.json").exists()


def test_a_toml_that_is_not_utf8_is_exit_2(tmp_path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "Gr\u00fcn"\n'.encode("latin-1"))
    for cmd in (["run", str(path), "--out", str(tmp_path / "o")], ["check", str(path)]):
        res = runner.invoke(app, cmd)
        assert res.exit_code == 2, res.output
        assert "not a UTF-8 text file" in res.output


def test_an_internal_failure_has_an_exit_code_of_its_own(tmp_path, monkeypatch) -> None:
    import wdrmpc.runner

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(wdrmpc.runner, "run", broken)
    res = runner.invoke(app, ["run", *SHORT, "--out", str(tmp_path / "o")])
    assert res.exit_code == 3, res.output
    assert "internal error: ZeroDivisionError: a bug" in res.output
    assert "Traceback" in res.output


def test_ctrl_c_is_exit_130_in_every_command(monkeypatch) -> None:
    import wdrmpc.preflight

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(wdrmpc.preflight, "check", interrupted)
    res = runner.invoke(app, ["check", "paper-38bus"])
    assert res.exit_code == 130, res.output
    assert "interrupted" in res.output


def test_the_exit_codes_are_in_the_help() -> None:
    res = runner.invoke(app, ["run", "--help"])
    text = " ".join(res.output.split())
    for code in ("1 if a period", "2 for bad input", "3 for an internal error", "130 if"):
        assert code in text


# ---------------------------------------------------------------- output folders
def test_out_onto_another_scenarios_run_is_refused_without_force(tmp_path) -> None:
    out = tmp_path / "o"
    first = ["run", *SHORT, "--target", "individual", "--epsilon", "0.001", "--out", str(out)]
    assert runner.invoke(app, first).exit_code == 0
    before = (out / "summary.json").read_text()
    other = tmp_path / "other.toml"
    other.write_text(NO_PV.replace('name = "no-pv"', 'name = "other"'))
    res = runner.invoke(app, ["run", str(other), *SHORT, "--out", str(out)])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert "holds a finished run of another scenario ('paper-38bus'" in text
    assert "--force" in text
    assert (out / "summary.json").read_text() == before  # untouched
    res = runner.invoke(app, ["run", str(other), *SHORT, "--out", str(out), "--force"])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "summary.json").read_text())["config"]["name"] == "other"


def test_the_default_output_folder_is_per_scenario(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "no-pv.toml"
    cfg.write_text(NO_PV)
    res = runner.invoke(app, ["run", str(cfg), *SHORT])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "results" / "no-pv" / "summary.json").exists()
    assert "outputs in results/no-pv" in res.output


def test_the_data_command_defaults_to_a_folder_per_scenario(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["data", "paper-38bus"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "results" / "paper-38bus" / "data" / "profiles.csv").exists()


# ---------------------------------------------------------------- interrupted saving
def test_an_interrupted_save_leaves_no_summary_and_says_how_to_resume(tmp_path,
                                                                      monkeypatch) -> None:
    import wdrmpc.runner

    def interrupted(self):
        raise KeyboardInterrupt

    out = tmp_path / "o"
    args = ["run", *SHORT, "--target", "individual", "--epsilon", "0.001", "--out", str(out)]
    assert runner.invoke(app, args).exit_code == 0  # an earlier, complete run
    monkeypatch.setattr(wdrmpc.runner.RunResult, "plot_power", interrupted)
    res = runner.invoke(app, args)
    assert res.exit_code == 130, res.output
    assert not (out / "summary.json").exists()  # no summary without the figures
    assert not list(out.glob(".*.tmp"))
    text = " ".join(res.output.split())
    assert f"the finished periods are kept in {out / 'periods.json'}" in text
    assert "rerun the same command" in text
    monkeypatch.undo()
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "already finished" in res.output
    assert (out / "summary.json").exists()
    assert (out / "power.png").exists()


# ---------------------------------------------------------------- run size
def test_a_run_too_large_for_memory_is_refused_before_any_work(tmp_path, monkeypatch) -> None:
    import wdrmpc.preflight

    monkeypatch.setattr(wdrmpc.preflight, "available_memory", lambda: 2e9)
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", "--periods", "1000000", "--out", str(out)])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert "time.periods = 1000000 needs about 1.14 TB of memory" in text
    assert "more than the 2 GB available; lower time.periods (--periods) to at most" in text
    assert not (out / "summary.json").exists()


def test_the_memory_estimate_names_the_largest_run_that_fits() -> None:
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.errors import ConfigError
    from wdrmpc.preflight import check_memory, memory_estimate

    cfg = with_overrides(load_config("paper-38bus"), periods=5000)
    need = memory_estimate(cfg, 38)
    check_memory(cfg, 38, available=need)  # fits exactly: no error
    with pytest.raises(ConfigError, match=r"to at most (\d+)") as err:
        check_memory(cfg, 38, available=need / 2)
    fit = int(str(err.value).split("to at most ")[1].split(",")[0])
    assert memory_estimate(with_overrides(cfg, periods=fit), 38) <= need / 2
    assert memory_estimate(with_overrides(cfg, periods=fit + 2), 38) > need / 2
    # the default run is far from any machine's limit
    assert memory_estimate(load_config("paper-38bus"), 38) < 1e9


# ---------------------------------------------------------------- outputs an engineer reads
@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    import wdrmpc

    out = tmp_path_factory.mktemp("outputs")
    res = wdrmpc.run("paper-38bus", periods=3, horizon=3, tests=100, rounds=1,
                     ac_scenarios=50, out=out)
    return res, out


def test_every_run_writes_a_voltage_and_a_generator_figure(short_run) -> None:
    _, out = short_run
    for name in ("voltage.png", "generators.png", "violations_by_hour.png", "power.png",
                 "soc.png", "charging_power.png"):
        assert (out / name).stat().st_size > 10_000, name


def test_trajectories_follow_cf_conventions(short_run) -> None:
    import xarray as xr

    res, out = short_run
    ds = xr.open_dataset(out / "trajectories.nc", engine="h5netcdf")
    assert ds.attrs["Conventions"].startswith("CF-")
    for name, var in ds.variables.items():
        assert var.attrs.get("long_name"), name
        if var.dtype.kind == "f":
            assert var.attrs.get("units"), name
    # the battery-power bounds are named as such (no v_* that reads like a voltage)
    assert "pb_tight_lo_mw" in ds
    assert "v_lo_mw" not in ds
    assert ds["pb_tight_hi_mw"].attrs["units"] == "MW"
    assert list(ds["clock"].values) == ["08:00", "09:00", "10:00"]
    assert list(ds["clock_edge"].values)[-1] == "11:00"
    # the AC check's voltage range per period and bus, beside the plan's
    lo, hi = ds["v_ac_min_pu"].values, ds["v_ac_max_pu"].values
    assert lo.shape == hi.shape == ds["v_pu"].shape
    assert np.all(lo <= hi)
    assert 0.9 < float(lo[:, 1:].min()) == pytest.approx(res.summary.ac.v_ac_min_pu)


def test_figures_name_the_run_and_keep_the_legend_off_the_data(short_run) -> None:
    res, _ = short_run
    for plot in (res.plot_voltage, res.plot_generators, res.plot_violations, res.plot_power,
                 res.plot_charging_power, res.plot_soc):
        fig = plot()
        title = fig._suptitle.get_text()
        assert "paper-38bus" in title
        assert "joint target, beta = 0.95, radius" in title
        fig.canvas.draw()
        for ax in fig.axes:
            legend = ax.get_legend()
            if legend is not None:
                assert legend.get_window_extent().x0 >= ax.get_window_extent().x1 - 1
        labels = [t.get_text() for ax in fig.axes for t in ax.texts]
        labels += [ax.get_ylabel() for ax in fig.axes]
        assert not any("P^B" in text for text in labels)


def test_violations_per_hour_add_up_to_the_reliability() -> None:
    import wdrmpc

    # the per-row reading at seed 0 misses its DG rows often enough to count per hour
    res = wdrmpc.run("paper-38bus", target="individual", epsilon=0.001, periods=6,
                     tests=400, rounds=1, ac_scenarios=0)
    rel = res.summary.reliability
    per_slot = rel.violated_per_slot
    # its PV units are curtailable: curtailment is a family of its own, apart from the DGs'
    assert set(per_slot) == {"joint", "soc", "charging_power", "generator", "curtailment",
                             "voltage", "substation"}
    for k, shares in per_slot.items():
        assert len(shares) == 6
        missed = 1.0 - rel.rate(k)  # a realisation violating in some slot
        assert max(shares) <= missed + 1e-12, k
        assert missed <= sum(shares) + 1e-12, k
    assert rel.joint < 1.0  # so the bound above is not vacuous


def _summary(joint: float, cost: float) -> Any:
    """A run summary with the given joint reliability and total cost, the rest filler."""
    from wdrmpc.config import Formulation, Method, TubeMode
    from wdrmpc.dro import AllocationSummary
    from wdrmpc.simulation import SoftReport
    from wdrmpc.summary import (
        CostSection,
        PeriodsSection,
        ReliabilitySection,
        RiskSection,
        RunSummary,
        TimingSection,
    )

    rates = dict.fromkeys(("soc", "charging_power", "generator", "voltage", "substation"), 1.0)
    return RunSummary(
        case="case38si", method=Method.WDR_MPC, formulation=Formulation.PROJECTED, seed=0,
        n_tests=1, tube_mode=TubeMode.ABSOLUTE,
        reliability=ReliabilitySection(joint=joint, **rates, ci95={}, max_violation={},
                                       n_tests=1, n_rounds=1),
        risk=RiskSection(target="individual", beta=0.95, epsilon=0.001, epsilon_used=0.001,
                         allocation=AllocationSummary(method="none: every row at 1 - beta")),
        cost=CostSection(generation=cost, substation=0.0, charging=0.0, degradation=0.0,
                         total=cost),
        timing=TimingSection(**dict.fromkeys(
            ("offline_s", "stage1_s", "precompute_s", "build_s", "online_s_per_period",
             "online_s_max", "solve_s_per_period", "evaluation_s", "total_s"), 0.0)),
        periods=PeriodsSection(count=0, soft=(), soft_summary=SoftReport(
            periods=(), count=0, families={}), objective=()))


def test_frontier_point_labels_do_not_overlap() -> None:
    import pandas as pd
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from wdrmpc.experiments._figures import fig_frontier

    def rec(variant, knob, x, joint, cost):
        return {"swept": {"variant": variant, knob: x, "seed": 0},
                "result": {"summary": _summary(joint, cost).as_dict()}}

    # two curves whose points crowd near reliability 1 (as the real frontier's do)
    records = {
        "frontier-38-wdr": [rec("wdr-joint", "beta", b, 0.99 + 0.001 * i, 1060 + 0.2 * i)
                            for i, b in enumerate((0.5, 0.7, 0.8, 0.9, 0.95, 0.99, 0.995))]
        + [rec("wdr-joint", "beta", 0.2, 0.6, 1000.0)],  # a far point: the rest crowd
        "frontier-38-ind": [rec("wdr-individual", "epsilon", e, 0.991 + 0.001 * i,
                                1060.1 + 0.2 * i)
                            for i, e in enumerate((0.001, 0.002, 0.005, 0.01, 0.02))],
    }
    fig = fig_frontier(records, pd.DataFrame())
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for ax in fig.axes for t in ax.texts]
    assert len(boxes) == 13
    overlaps = [(i, j) for i in range(len(boxes)) for j in range(i)
                if boxes[i].overlaps(boxes[j])]
    assert overlaps == []


def test_trajectories_file_is_what_to_netcdf_writes(short_run, tmp_path) -> None:
    """The run writes trajectories.nc through the h5netcdf store directly (no dask
    scheduler query): the same file, to the byte, as ``Dataset.to_netcdf``."""
    res, out = short_run
    ref = tmp_path / "ref.nc"
    res.trajectories.to_netcdf(ref, engine="h5netcdf")
    assert (out / "trajectories.nc").read_bytes() == ref.read_bytes()
