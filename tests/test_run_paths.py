"""What a new user meets on the run path: grids without PV, output folders, exit codes."""

from __future__ import annotations

import json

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
