"""Sweeps on dask: spec validation, a local-cluster sweep, a killed worker, resumption."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import pytest

from wdrmpc.errors import ConfigError
from wdrmpc.sweep import SweepSpec, load_spec, point_id, run_points, run_summary, run_sweep

distributed = pytest.importorskip("distributed")

TINY = {"periods": [2], "horizon": [3], "tests": [100]}


def _spec(path: Path, body: str) -> Path:
    path.write_text(textwrap.dedent(body), encoding="utf-8")
    return path


def _tiny_spec(tmp_path: Path, seeds: str = "[0, 1]", eps: str = "[0.0, 0.05]") -> Path:
    return _spec(tmp_path / "spec.toml", f"""
        base = "paper-38bus"
        seeds = {seeds}
        [grid]
        epsilon = {eps}
        periods = [2]
        horizon = [3]
        tests = [100]
    """)


# ------------------------------------------------------------------ spec (no dask)
def test_spec_points_are_product_times_seeds(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path / "s.toml", """
        base = "paper-38bus"
        seeds = [0, 1, 2]
        [grid]
        epsilon = [0.0, 0.05]
        method = ["wdr-mpc", "saa-mpc"]
    """))
    points = spec.points()
    assert len(points) == 2 * 2 * 3
    assert len({p.point_id for p in points}) == len(points)
    assert spec.parameters == ["epsilon", "method"]
    # an integer radius is a float; ids do not depend on the key order or the process
    assert spec.grid["epsilon"] == (0.0, 0.05)
    assert point_id({"a": 1, "b": "x"}, 3) == point_id({"b": "x", "a": 1}, 3)
    assert point_id({"a": 1}, 3) != point_id({"a": 1}, 4)
    assert points[0].point_id.startswith("epsilon-0_method-wdr-mpc_seed-0__")


def test_spec_relative_base_path(tmp_path: Path) -> None:
    from wdrmpc.config import dump_config, load_config

    dump_config(load_config("paper-38bus"), tmp_path / "my.toml")
    spec = load_spec(_spec(tmp_path / "s.toml", 'base = "my.toml"\nseeds = [0]\n'))
    assert Path(spec.base) == (tmp_path / "my.toml").resolve()
    assert len(spec.points()) == 1


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ('base = "paper-38bus"\nseeds = [0]\ncolour = 1\n', "colour"),
        ('base = "paper-38bus"\nseeds = [0]\n[grid]\nepsilonn = [0.1]\n', "epsilonn"),
        ('base = "paper-38bus"\nseeds = [0]\n[grid]\nbeta = []\n', "grid.beta"),
        ('base = "paper-38bus"\nseeds = [0]\n[grid]\ntests = [1.5]\n', "grid.tests"),
        ('base = "paper-38bus"\nseeds = [0]\n[grid]\nepsilon = ["big"]\n', "grid.epsilon"),
        ('base = "paper-38bus"\nseeds = [0]\n[grid]\nperiods = [true]\n', "grid.periods"),
        ('base = "paper-38bus"\nseeds = [0]\n[grid]\nperiods = 4\n', "grid.periods"),
        ('base = "paper-38bus"\nseeds = [0]\n[grid]\nhorizon = [3, 3]\n', "grid.horizon"),
        ('base = "paper-38bus"\nseeds = [0]\n[grid]\nseed = [1]\n', "seed"),
        ('base = "paper-38bus"\nseeds = []\n', "seeds"),
        ('base = "paper-38bus"\nseeds = ["a"]\n', "seeds"),
        ('seeds = [0]\n', "base"),
        ('base = "paper-38bus"\n', "seeds"),
        ('base = "paper-38bus"\nseeds = [0]\ngrid = [1]\n', "grid"),
    ],
)
def test_bad_spec_names_the_field(tmp_path: Path, body: str, field: str) -> None:
    path = _spec(tmp_path / "bad.toml", body)
    with pytest.raises(ConfigError, match=field):
        load_spec(path)


def test_bad_value_rejected_before_any_run(tmp_path: Path) -> None:
    path = _spec(tmp_path / "bad.toml", """
        base = "paper-38bus"
        seeds = [0]
        [grid]
        beta = [0.05, 7.0]
    """)
    with pytest.raises(ConfigError, match="beta"):
        run_sweep(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with pytest.raises(ConfigError, match="neither a built-in"):
        run_sweep(SweepSpec(base="no-such-case", seeds=(0,)), tmp_path / "out")


def test_bad_tasks_rejected(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="twice"):
        run_points([("a", "paper-38bus", {}), ("a", "paper-38bus", {})], tmp_path)
    with pytest.raises(ConfigError, match="safe folder name"):
        run_points([("../x", "paper-38bus", {})], tmp_path)
    with pytest.raises(ConfigError, match="retries"):
        run_points([], tmp_path, retries=-1)


def test_cli_bad_spec_exits_2(tmp_path: Path) -> None:
    import typer
    from typer.testing import CliRunner

    from wdrmpc.sweep._cli import sweep_cmd

    app = typer.Typer()
    app.command("sweep")(sweep_cmd)
    app.command("other")(lambda: None)  # keep "sweep" a subcommand
    path = _spec(tmp_path / "bad.toml", 'base = "paper-38bus"\nseeds = [0]\n[grid]\nbeta = []\n')
    result = CliRunner().invoke(app, ["sweep", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "grid.beta" in result.output


# ------------------------------------------------------------------ on a cluster
@pytest.fixture(scope="module")
def client() -> Iterator[Any]:
    """One 2-worker loopback cluster shared by the tests below (startup costs seconds)."""
    import cloudpickle
    from distributed import Client, LocalCluster

    # the runners below live in this test module, which workers cannot import
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as c:
        yield c
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def test_sweep_on_own_local_cluster(tmp_path: Path) -> None:
    """The default path: run_sweep starts (and stops) its own 2-worker cluster."""
    out = tmp_path / "out"
    result = run_sweep(_tiny_spec(tmp_path), out, n_workers=2)
    assert result.complete
    assert len(result.computed) == 4
    assert not result.errors
    for point in result.points:
        summary = json.loads((out / "points" / point.point_id / "summary.json").read_text())
        assert summary["seed"] == point.seed
        assert summary["config"]["risk"]["epsilon"] == point.params["epsilon"]
        assert summary["config"]["time"]["periods"] == 2
        assert 0.0 <= summary["reliability"]["joint"] <= 1.0
    frame = result.frame
    assert len(frame) == 4
    assert set(frame["status"]) == {"ok"}
    for column in ("point_id", "epsilon", "seed", "reliability.joint", "cost.total",
                   "timing.online_s_per_period"):
        assert column in frame.columns
    assert (out / "results.csv").is_file()
    assert [p.name for p in result.figures] == ["epsilon.png"]
    assert result.figures[0].stat().st_size > 0
    assert not list(out.rglob("*.tmp"))


def _crash_once(marks: Path, config: Any, overrides: dict[str, Any]) -> dict[str, Any]:
    """Kill this worker process the first time the marked point runs."""
    marker = marks / f"crashed-{overrides['seed']}"
    if overrides["seed"] == 1 and not marker.exists():
        marker.touch()
        os._exit(1)
    return run_summary(config, overrides)


def test_worker_killed_mid_sweep(tmp_path: Path, client: Any) -> None:
    out = tmp_path / "out"
    result = run_sweep(_tiny_spec(tmp_path, seeds="[0, 1, 2]"), out, client=client,
                       runner=partial(_crash_once, tmp_path))
    assert (tmp_path / "crashed-1").exists(), "the worker was never killed"
    assert result.complete
    assert len(result.computed) == 6
    assert not result.errors


def _fail_on_seed_1(marks: Path, config: Any, overrides: dict[str, Any]) -> dict[str, Any]:
    log = marks / "attempts.log"
    with log.open("a") as fh:
        fh.write(f"{overrides['seed']}\n")
    if overrides["seed"] == 1:
        raise RuntimeError("solver blew up on purpose")
    return run_summary(config, overrides)


def test_failing_point_retried_recorded_then_recomputed(tmp_path: Path, client: Any) -> None:
    out = tmp_path / "out"
    spec = _tiny_spec(tmp_path, eps="[0.05]")
    result = run_sweep(spec, out, client=client, retries=2,
                       runner=partial(_fail_on_seed_1, tmp_path))
    assert not result.complete
    (bad,) = result.errors
    assert "seed-1" in bad
    attempts = (tmp_path / "attempts.log").read_text().split()
    assert attempts.count("1") == 3  # one try plus two retries
    record = json.loads((out / "points" / bad / "error.json").read_text())
    assert record["error"] == "RuntimeError"
    assert "on purpose" in record["message"]
    assert "_fail_on_seed_1" in record["traceback"]
    assert list(result.frame["status"]) == ["ok", "error"]
    # the rerun computes only the failed point and clears its error record
    again = run_sweep(spec, out, client=client)
    assert again.computed == (bad,)
    assert len(again.skipped) == 1
    assert again.complete
    assert not (out / "points" / bad / "error.json").exists()


def test_rerun_computes_only_missing_points(tmp_path: Path, client: Any) -> None:
    out = tmp_path / "out"
    spec = _tiny_spec(tmp_path)
    first = run_sweep(spec, out, client=client)
    assert len(first.computed) == 4
    # simulate a sweep killed before two points finished (one left a stray temp file)
    lost = [p.point_id for p in first.points[1:3]]
    for pid in lost:
        (out / "points" / pid / "summary.json").unlink()
    (out / "points" / lost[0] / ".summary.json.123.tmp").write_text("{trunc")
    kept = {p.point_id: (out / "points" / p.point_id / "summary.json").stat().st_mtime_ns
            for p in first.points if p.point_id not in lost}
    time.sleep(0.01)
    second = run_sweep(spec, out, client=client)
    assert sorted(second.computed) == sorted(lost)
    assert sorted(second.skipped) == sorted(kept)
    for pid, mtime in kept.items():
        assert (out / "points" / pid / "summary.json").stat().st_mtime_ns == mtime
    # nothing left to do: no cluster needed, nothing recomputed
    third = run_sweep(spec, out)
    assert third.computed == ()
    assert len(third.skipped) == 4
    assert third.report.dashboard is None


@pytest.mark.slow
def test_whole_sweep_killed_then_resumed(tmp_path: Path) -> None:
    """Kill the sweep process after some points finished; the rerun does only the rest."""
    spec = _spec(tmp_path / "spec.toml", """
        base = "paper-38bus"
        seeds = [0, 1, 2, 3, 4, 5, 6, 7]
        [grid]
        epsilon = [0.0, 0.05]
        periods = [4]
        tests = [2000]
    """)
    out = tmp_path / "out"
    code = ("import sys\nfrom wdrmpc.sweep import run_sweep\n"
            "if __name__ == '__main__':\n"
            "    run_sweep(sys.argv[1], sys.argv[2], n_workers=1)\n")
    script = tmp_path / "go.py"
    script.write_text(code)
    proc = subprocess.Popen([sys.executable, str(script), str(spec), str(out)],
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if len(list(out.glob("points/*/summary.json"))) >= 3:
                break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, 9)
        proc.wait()
    done = {p.parent.name for p in out.glob("points/*/summary.json")}
    assert 3 <= len(done) < 16
    result = run_sweep(spec, out, n_workers=2)
    assert set(result.skipped) == done
    assert len(result.computed) == 16 - len(done)
    assert result.complete


def _circular(config: Any, overrides: dict[str, Any]) -> dict[str, Any]:
    """A summary that comes back from the worker but cannot be written as JSON."""
    summary: dict[str, Any] = {"seed": overrides.get("seed", 0)}
    summary["self"] = summary
    return summary


def test_a_point_whose_summary_cannot_be_written_is_named(
    tmp_path: Path, client: Any, caplog: pytest.LogCaptureFixture
) -> None:
    out = tmp_path / "out"
    with caplog.at_level(logging.WARNING, logger="wdrmpc.sweep._engine"):
        report = run_points([("p-circular", "paper-38bus", {"seed": 3})], out, client=client,
                            runner=_circular)
    assert report.computed == ()
    record = report.errors["p-circular"]
    summary = out / "points" / "p-circular" / "summary.json"
    assert record["message"].startswith(f"writing {summary} failed: ")
    assert not summary.exists()
    assert json.loads((out / "points" / "p-circular" / "error.json").read_text()) == record
    (line,) = [r.getMessage() for r in caplog.records if "p-circular" in r.getMessage()]
    assert f"point p-circular finished but writing {summary} failed (ValueError" in line
    assert "the next run recomputes it" in line


def test_grid_keys_are_the_run_overrides() -> None:
    """Every ``wdrmpc run`` override but ``seed`` is a grid key (target, allocation and an
    ``"auto"`` radius included)."""
    from wdrmpc.config import OVERRIDE_FIELDS
    from wdrmpc.sweep._spec import GRID_FIELDS

    assert set(GRID_FIELDS) == set(OVERRIDE_FIELDS) - {"seed"}
    assert str in GRID_FIELDS["epsilon"]
