"""The benchmark harness (``benchmarks/_harness.py``) and the table ``benchmarks/run.py`` runs.

Fast: nothing is solved; the revision loader unpacks this checkout's own ``HEAD``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def harness(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.syspath_prepend(str(BENCH))
    import _harness

    return _harness


@pytest.fixture
def run_module(harness: Any) -> Any:
    import run

    return run


def test_every_script_is_in_the_table_and_every_entry_exists(harness: Any) -> None:
    scripts = {b.script for b in harness.BENCHMARKS}
    names = [b.name for b in harness.BENCHMARKS]
    assert len(set(names)) == len(names)
    on_disk = {p.name for p in BENCH.glob("*.py")} - {"_harness.py", "run.py",
                                                      "synthetic_feeder.py"}
    assert scripts == on_disk  # a new script is registered; a removed one leaves the table


def test_failing_benchmarks_are_reported_after_the_rest(
    run_module: Any, harness: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    ran: list[list[str]] = []

    def fake_run(cmd: list[str], **_: Any) -> subprocess.CompletedProcess[str]:
        ran.append(cmd)
        code = 3 if cmd[1].endswith("bench_dro.py") else 0
        return subprocess.CompletedProcess(cmd, code, stdout="out\n", stderr="boom\n")

    monkeypatch.setattr(run_module.subprocess, "run", fake_run)
    benches = [b for b in harness.BENCHMARKS if b.in_make_bench]
    failures = run_module.run(benches, tmp_path, quick=True)
    assert len(ran) == len(benches)  # the failure did not stop the others
    assert len(failures) == 1
    assert failures[0].startswith("dro (")
    assert "exited with 3" in failures[0]
    assert (tmp_path / "dro.txt").read_text() == "out\nboom\n"  # the failing output is kept
    assert (tmp_path / "stage1.txt").read_text() == "out\n"


def test_commands_fill_the_placeholders(run_module: Any, harness: Any) -> None:
    memory = next(b for b in harness.BENCHMARKS if b.name == "memory")
    cmd = run_module.command(memory, quick=True, tmp="/scratch", extra=["--x"])
    assert cmd[:2] == [sys.executable, str(BENCH / "peak_memory.py")]
    assert str(Path(sys.executable).parent / "wdrmpc") in cmd
    assert cmd[-4:] == ["--quick", "--out", "/scratch", "--x"]
    assert not any("{" in a for a in cmd)


def test_run_refuses_unknown_names_and_stray_arguments(run_module: Any) -> None:
    with pytest.raises(SystemExit):
        run_module.main(["no-such-benchmark"])
    with pytest.raises(SystemExit):
        run_module.main(["dro", "ac", "--", "--repeat", "1"])


def test_timers_take_the_best_and_the_median(harness: Any,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    clock = iter([0.0, 3.0, 10.0, 11.0, 20.0, 22.0] * 2)
    monkeypatch.setattr(harness.time, "perf_counter", lambda: next(clock))
    calls = iter(range(10))
    assert harness.best_of(lambda: next(calls), 3) == (1.0, 2)
    assert harness.median_of(lambda: next(calls), 3) == (2.0, 5)
    with pytest.raises(ValueError, match="repeat"):
        harness.best_of(lambda: None, 0)


def test_results_go_to_one_folder_with_their_meta(harness: Any, tmp_path: Path) -> None:
    assert harness.RESULTS == harness.REPO / "results" / "bench"
    import numpy as np

    path = harness.write_results("x", {"rows": [{"s": np.float64(1.5)}], "a": np.arange(2)},
                                 harness.markdown_table(["h1", "h2"], [[1, 2]]), tmp_path)
    data = json.loads(path.read_text())
    assert data["rows"] == [{"s": 1.5}]
    assert data["a"] == [0, 1]
    assert {"commit", "date", "cpus", "python"} <= set(data["meta"])
    assert (tmp_path / "x.md").read_text() == "| h1 | h2 |\n|---|---|\n| 1 | 2 |\n"


def test_the_memory_probe_sees_a_child_allocation(harness: Any) -> None:
    code = "import time; b = bytearray(200 * 2**20); b[::4096] = b'x' * len(b[::4096]); " \
           "time.sleep(1.0)"
    r = harness.measure_tree([sys.executable, "-c", code], interval=0.05, quiet=True)
    assert r["returncode"] == 0
    assert r["peak_tree_mb"] >= 200
    assert r["peak_process_mb"] >= 200


def test_child_results_are_read_back(harness: Any) -> None:
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import _harness; print('noise'); "
            "_harness.emit({'a': 1})")
    ok = harness.run_child([sys.executable, "-c", code, str(BENCH)], timeout=60)
    assert ok["status"] == "ok"
    assert ok["a"] == 1
    bad = harness.run_child([sys.executable, "-c", "raise SystemExit('nope')"], timeout=60)
    assert bad["status"] == "error"
    assert "nope" in bad["note"]


def test_a_revision_loads_beside_this_tree(harness: Any) -> None:
    if subprocess.run(["git", "-C", str(BENCH), "rev-parse", "HEAD"],
                      capture_output=True, check=False).returncode != 0:
        pytest.skip("not a git checkout")
    import wdrmpc.errors

    with harness.Revision("HEAD") as rev:
        old = rev.module("errors.py")
        assert old is not wdrmpc.errors
        assert old.__name__.startswith("wdrmpc_")
        assert Path(old.__file__).is_relative_to(rev.src)
        assert issubclass(old.NetworkError, ValueError)
        assert str(rev.src) in rev.env()["PYTHONPATH"]
        root = rev.root
        with pytest.raises(FileNotFoundError, match="no src/wdrmpc/nope.py"):
            rev.module("nope.py")
    assert root is not None
    assert not root.exists()  # removed on exit
    with pytest.raises(SystemExit, match="no-such-revision"):
        harness.Revision("no-such-revision")


def test_named_cases(harness: Any) -> None:
    cfg = harness.scenario("paper-38bus", static_samples=100)
    assert cfg.risk.target == "individual"
    assert cfg.risk.epsilon == pytest.approx(0.001)
    assert harness.pv_history(cfg) == "whole year"  # N >= 60: the whole year's PV days
    assert harness.pv_history(harness.scenario("paper-38bus")).startswith("months ")
    with pytest.raises(SystemExit, match="unknown case"):
        harness.case("paper-39bus")


def test_a_cvxpy_difference_above_the_tolerance_fails(harness: Any) -> None:
    from bench_stage2 import CVXPY_REL_TOL, cvxpy_difference

    rel, failure = cvxpy_difference("c", 16, 10, [100.0, 200.0], [100.0, 200.0 * (1 + 1e-9)])
    assert rel == pytest.approx(1e-9)
    assert failure is None
    rel, failure = cvxpy_difference("c", 16, 10, [100.0, 200.0],
                                    [100.0 * (1 + 3 * CVXPY_REL_TOL), 200.0])
    assert rel == pytest.approx(3 * CVXPY_REL_TOL / (1 + 3 * CVXPY_REL_TOL))
    assert failure is not None
    assert "c Tc=16 N=10" in failure
    _, failure = cvxpy_difference("c", 16, 10, [100.0], [float("nan")])
    assert failure is not None  # a NaN objective is no agreement


def test_reliability_table_prints_cells_without_a_per_row_baseline(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.syspath_prepend(str(BENCH))
    import bench_reliability as br

    name = "joint at the config's radius beta 0.95"
    run = {"joint": 0.9, "cost": 100.0, "soft": 0, "eps": 0.001, "level": 0.05,
           "box": False, "planning_s": 2.0}
    done = {br._key("grid", "config", name, s): dict(run, joint=j, soft=s)
            for s, j in enumerate([1.0, 0.9])}
    rows = br.table(done, ["grid"], ["config"], [name], seeds=2)[2:]
    assert len(rows) == 1  # no per-row run or box: the row is still printed
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    # draws, mean (its SE), promise, worst, draws >= beta (Wilson), certified, soft periods
    assert cells[3:10] == ["2", "0.950 (0.050)", "no promise", "0.900", "1/2 (0.09-0.91)",
                           "n/a", "1"]
    assert cells[11:14] == ["n/a", "n/a", "n/a"]
    assert cells[15] == "0.0500"  # the mean level
    done[br._key("grid", "config", "wdr-mpc per row (paper)", 0)] = dict(run, cost=80.0)
    done[br._key("grid", "config", "robust box", 0)] = dict(run, cost=120.0)
    rows = br.table(done, ["grid"], ["config"], [name], seeds=2)[2:]
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert cells[11:14] == ["+25.00 %", "-16.67 %", "0.50"]


def test_reliability_verdict_says_when_draws_promised_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A marginal cell whose draws certified nothing (the box was forced) is marked: the
    verdict then tests the procedure over draws, not a promise each run printed."""
    monkeypatch.syspath_prepend(str(BENCH))
    import bench_reliability as br

    name = "joint marginal beta 0.95"
    run = {"joint": 1.0, "cost": 100.0, "soft": 0, "eps": 0.0, "level": 0.0, "box": True,
           "planning_s": 1.0, "certified": False}
    done = {br._key("grid", "N30", name, s): dict(run) for s in range(2)}
    cells = [c.strip() for c in br.table(done, ["grid"], ["N30"], [name], seeds=2)[2]
             .strip("|").split("|")]
    assert cells[5] == "met (0/2 promised)"
    assert cells[8] == "0/2"
    done[br._key("grid", "N30", name, 1)] = dict(run, certified=True)
    cells = [c.strip() for c in br.table(done, ["grid"], ["N30"], [name], seeds=2)[2]
             .strip("|").split("|")]
    assert cells[5] == "met (1/2 promised)"
