"""``benchmarks/run.py`` reports failing sub-benchmarks instead of swallowing them."""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def run_module(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.syspath_prepend(str(BENCH))
    import run

    return run


def _fake_probe(monkeypatch: pytest.MonkeyPatch, returncode: int) -> None:
    probe = types.ModuleType("peak_memory")
    probe.measure = lambda cmd, quiet=False: {  # type: ignore[attr-defined]
        "returncode": returncode, "wall_s": 1.0, "peak_tree_mb": 1.0, "peak_process_mb": 1.0}
    monkeypatch.setitem(sys.modules, "peak_memory", probe)


def test_failing_scripts_and_memory_probe_are_reported(
    run_module: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    def fake_run(cmd: list[str], **_: Any) -> subprocess.CompletedProcess[str]:
        code = 3 if "bench_dro.py" in cmd[1] else 0
        return subprocess.CompletedProcess(cmd, code, stdout="out\n", stderr="boom\n")

    monkeypatch.setattr(run_module.subprocess, "run", fake_run)
    _fake_probe(monkeypatch, returncode=2)
    failures = run_module._other_benchmarks(tmp_path, quick=True)
    assert len(failures) == 2
    assert "dro benchmark" in failures[0]
    assert "exited with 3" in failures[0]
    assert "memory probe" in failures[1]
    assert "exited with 2" in failures[1]
    assert (tmp_path / "dro.txt").read_text() == "out\nboom\n"  # the failing output is kept


def test_passing_sub_benchmarks_report_nothing(
    run_module: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(run_module.subprocess, "run",
                        lambda cmd, **_: subprocess.CompletedProcess(cmd, 0, stdout="", stderr=""))
    _fake_probe(monkeypatch, returncode=0)
    assert run_module._other_benchmarks(tmp_path, quick=True) == []


def test_a_cvxpy_difference_above_the_tolerance_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(BENCH))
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
