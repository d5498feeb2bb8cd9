"""A fleet of backtests on the sweep engine; Ctrl-C on a sweep (docs/backtest.md)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest


def _spec(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "fleet.toml"
    path.write_text(body)
    return path


def test_fleet_spec_errors_name_the_key(tmp_path: Path) -> None:
    from wdrmpc.errors import ConfigError
    from wdrmpc.sweep import load_fleet

    with pytest.raises(ConfigError, match="'feeders' must be"):
        load_fleet(_spec(tmp_path, "feeders = []\n"))
    with pytest.raises(ConfigError, match="unknown key\\(s\\) \\['windows'\\]"):
        load_fleet(_spec(tmp_path, 'feeders = ["paper-38bus"]\n[backtest]\nwindows = 3\n'))
    with pytest.raises(ConfigError, match="neither a built-in config"):
        load_fleet(_spec(tmp_path, 'feeders = ["nowhere.toml"]\n'))
    with pytest.raises(ConfigError, match="unknown plan"):
        load_fleet(_spec(tmp_path, 'feeders = ["paper-38bus"]\n[backtest]\nplans = ["x"]\n'))
    folder = tmp_path / "configs"
    folder.mkdir()
    (folder / "a.toml").write_text('case = "case38si"\n')
    fleet = load_fleet(_spec(tmp_path, 'feeders = ["paper-38bus", "configs"]\n'))
    assert fleet.names() == ("paper-38bus", "a")


def test_fleet_runs_every_feeder_and_resumes(tmp_path: Path) -> None:
    from wdrmpc.backtest import DAYS_FILE
    from wdrmpc.sweep import run_fleet

    spec = _spec(tmp_path, '\n'.join([
        'feeders = ["paper-38bus", "paper-94bus"]', "[backtest]", "window = 25",
        'start = "2025-05-01"', 'end = "2025-05-02"', 'plans = ["rolling", "box"]',
        "ev_draws = 10", "theta_start = 6.0"]) + "\n")
    out = tmp_path / "out"
    lines: list[str] = []
    first = run_fleet(spec, out, n_workers=1, on_task=lines.append)
    assert first.feeders_written == ("paper-38bus", "paper-94bus")
    assert len(lines) == 4  # one per feeder and plan, as each finishes
    assert any(ln.startswith("paper-94bus: rolling finished, 2 days (resumed at day 0)")
               for ln in lines)
    assert sum("2 of the feeder's 2 plans done" in ln for ln in lines) == 2
    table = pd.read_csv(first.table)
    assert sorted(zip(table.feeder, table.plan, strict=True)) == [
        ("paper-38bus", "box"), ("paper-38bus", "rolling"), ("paper-94bus", "box"),
        ("paper-94bus", "rolling")]
    assert (table.days == 2).all()
    days = (out / "paper-94bus" / "rolling" / DAYS_FILE).read_text()
    again = run_fleet(spec, out, n_workers=1)
    assert sorted(again.report.skipped) == sorted(first.report.order)
    assert not again.report.computed
    assert (out / "paper-94bus" / "rolling" / DAYS_FILE).read_text() == days
    assert (out / "paper-38bus" / "backtest.json").is_file()


@pytest.mark.slow
def test_ctrl_c_on_a_sweep_prints_one_line(tmp_path: Path) -> None:
    spec = tmp_path / "sweep.toml"
    spec.write_text('base = "paper-38bus"\nseeds = [0, 1, 2, 3]\n[grid]\ntests = [200000]\n')
    exe = Path(sys.executable).parent / "wdrmpc"
    # SIGINT back to its default in the child: a shell's background job (as the test run
    # itself may be) passes it on ignored, and Ctrl-C would then not reach the command
    proc = subprocess.Popen([str(exe), "sweep", str(spec), "--out", str(tmp_path / "o")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120  # the cluster up and the points running
    while time.time() < deadline and not (tmp_path / "o" / "points").is_dir():
        time.sleep(0.2)
    time.sleep(10)
    assert proc.poll() is None, "the sweep finished before Ctrl-C: make its points longer"
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("interrupted:")
    assert "rerun" in lines[0]
