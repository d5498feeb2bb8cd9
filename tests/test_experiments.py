"""Experiment specs, the resumable runner, and (slow) the full quick reproduction."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from wdrmpc.experiments import MEASURES, Experiment, resolve_config, run_experiment


@pytest.fixture
def counting_measure(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    calls: list[dict[str, Any]] = []

    def measure(cfg: Any, params: Mapping[str, Any]) -> dict[str, Any]:
        calls.append(dict(params))
        return {"epsilon": cfg.risk.epsilon, "n_stations": len(cfg.stations)}

    monkeypatch.setitem(MEASURES, "count", measure)
    return calls


@pytest.fixture(scope="module")
def client() -> Any:
    """An in-process dask client: the monkeypatched measure is visible to its workers."""
    from distributed import Client

    with Client(processes=False, n_workers=1, threads_per_worker=1,
                dashboard_address=None) as c:
        yield c


def _spec(**kw: Any) -> Experiment:
    base: dict[str, Any] = {"name": "tiny", "config": "paper-38bus", "measure": "count",
                            "sweep": {"epsilon": (0.0, 0.001, 0.002)}, "fixed": {"tests": 10}}
    base.update(kw)
    return Experiment(**base)


def test_spec_points_and_ids() -> None:
    exp = _spec(measure="run")
    pts = exp.points()
    assert [p.swept for p in pts] == [{"epsilon": 0.0}, {"epsilon": 0.001}, {"epsilon": 0.002}]
    assert all(p.params["tests"] == 10 for p in pts)
    assert len({p.id for p in pts}) == 3
    # a changed shared override changes every id (no stale cache)
    other = _spec(measure="run", fixed={"tests": 11}).points()
    assert not {p.id for p in pts} & {p.id for p in other}
    # quick overrides and sweep
    q = _spec(measure="run", quick={"periods": 2}, quick_sweep={"epsilon": (0.0,)}).points(True)
    assert len(q) == 1
    assert q[0].params["periods"] == 2


def test_spec_rejects_unknown_keys_and_bad_sweeps() -> None:
    with pytest.raises(ValueError, match="unknown sweep key"):
        _spec(sweep={"epsilonn": (0.0,)})
    with pytest.raises(ValueError, match="must be a tuple"):
        _spec(sweep={"method": "wdr-mpc"})
    with pytest.raises(ValueError, match="may only use"):
        _spec(name="a b")


def test_unknown_measure_is_named(tmp_path: Path) -> None:
    with pytest.raises(KeyError, match="unknown measure"):
        run_experiment(_spec(measure="nope"), tmp_path)  # raised before any cluster starts


def test_resolve_config_stations() -> None:
    cfg = resolve_config("paper-94bus", {"stations": (2, 6, 10), "beta": 0.9})
    assert [s.bus for s in cfg.stations] == [2, 6, 10]
    assert cfg.risk.beta == 0.9


@pytest.mark.parametrize("quick", [False, True])
def test_every_paper_point_has_enough_pv_days(quick: bool) -> None:
    # the full reproduction once failed at N = 100 (92 summer days); check every point
    # of every paper experiment resolves and leaves at least one PV test day
    from wdrmpc.data import pv_days_per_unit
    from wdrmpc.experiments import PAPER_EXPERIMENTS

    days: dict[tuple[str, tuple[int, ...]], int] = {}
    for exp in PAPER_EXPERIMENTS:
        for point in exp.points(quick):
            cfg = resolve_config(exp.config, point.params)
            key = (cfg.data.pv_weather, cfg.data.pv_months)
            if key not in days:
                days[key] = pv_days_per_unit(*key).shape[0]
            assert cfg.risk.static_samples < days[key], (point.id, days[key])


def test_runner_caches_and_resumes(tmp_path: Path, counting_measure: list[dict[str, Any]],
                                   client: Any) -> None:
    exp = _spec()
    first = run_experiment(exp, tmp_path, client=client)
    assert len(first.computed) == 3
    assert len(counting_measure) == 3
    files = sorted((tmp_path / "points").glob("*/summary.json"))
    assert len(files) == 3
    assert not list((tmp_path / "points").rglob("*.tmp"))
    rec = json.loads(files[0].read_text())
    assert {"params", "result", "elapsed_s", "measure"} <= set(rec)
    assert {"id", "swept"} <= set(first.records()[0])

    # a killed run: one point never finished
    killed = exp.points()[1]
    (tmp_path / "points" / killed.id / "summary.json").unlink()
    again = run_experiment(exp, tmp_path, client=client)
    assert again.computed == [killed.id]
    assert len(counting_measure) == 4
    assert [r["result"]["epsilon"] for r in again.records()] == [0.0, 0.001, 0.002]

    # nothing missing: nothing computed
    assert run_experiment(exp, tmp_path, client=client).computed == []
    assert len(counting_measure) == 4


def test_runner_recomputes_a_corrupt_point(tmp_path: Path,
                                           counting_measure: list[dict[str, Any]],
                                           client: Any) -> None:
    exp = _spec(sweep={"epsilon": (0.0,)})
    run_experiment(exp, tmp_path, client=client)
    path = tmp_path / "points" / exp.points()[0].id / "summary.json"
    path.write_text("{truncated", encoding="utf-8")
    assert run_experiment(exp, tmp_path, client=client).computed == [exp.points()[0].id]


def test_tubes_measure_runs(tmp_path: Path, client: Any) -> None:
    exp = Experiment(name="eps", config="paper-38bus", measure="tubes",
                     sweep={"epsilon": (0.0, 0.005)}, fixed={"periods": 2})
    recs = run_experiment(exp, tmp_path, client=client).records()
    dyn = [r["result"]["dynamic_radius_mwh"] for r in recs]
    sta = [r["result"]["static_radius_mw"] for r in recs]
    # a larger Wasserstein ball can only raise the worst-case CVaR
    assert dyn[1] >= dyn[0] - 1e-12
    assert sta[1] > sta[0]


@pytest.fixture(scope="module")
def quick_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from wdrmpc.experiments import reproduce

    out = tmp_path_factory.mktemp("reproduce")
    reproduce(out, quick=True)
    return out


@pytest.mark.slow
def test_reproduce_quick_writes_everything(quick_out: Path) -> None:
    import pandas as pd

    for name in ("table1", "table2", "table3", "table4", "ac"):
        assert (quick_out / f"{name}.csv").stat().st_size > 0
        assert (quick_out / f"{name}.md").read_text().count("|") > 10
        assert len(pd.read_csv(quick_out / f"{name}.csv")) > 0
    for i in range(2, 8):
        assert (quick_out / f"fig{i}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (quick_out / "report.md").read_text()
    for i in range(2, 8):
        assert f"(fig{i}.png)" in md
    t1 = pd.read_csv(quick_out / "table1.csv")
    assert set(t1["epsilon"]) == {0.0, 0.001, 0.002, 0.005}
    t4 = pd.read_csv(quick_out / "table4.csv")
    assert sorted(set(t4["n_stations"])) == [1, 2, 4, 6]
    bt = pd.read_csv(quick_out / "backtest.csv")
    assert list(bt["label"]) == ["rolling", "per-row", "box"]
    assert (bt["days"] == 29).all()  # 31 January .. 28 February, the same days for each
    assert "(fig_backtest.png)" in md
    assert "A year of operation" in md


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def _require_chromium() -> str:
    """The browser's path; without one, skip locally but fail in CI (``CI=true``)."""
    browser = _chromium()
    if browser is None:
        msg = "no chromium/google-chrome on PATH (CI installs Debian's chromium)"
        if _in_ci():
            pytest.fail(f"{msg}; CI requires the browser for the report test")
        pytest.skip(msg)
    return browser


@pytest.mark.parametrize(("ci", "outcome"), [("true", "failed"), ("", "skipped")])
def test_a_missing_browser_fails_in_ci_and_skips_elsewhere(
    monkeypatch: pytest.MonkeyPatch, ci: str, outcome: str
) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setenv("CI", ci)
    expected = pytest.fail.Exception if outcome == "failed" else pytest.skip.Exception
    with pytest.raises(expected):
        _require_chromium()


@pytest.mark.slow
def test_report_html_opens_in_headless_chromium(quick_out: Path) -> None:
    browser = _require_chromium()
    html = (quick_out / "report.html").read_text(encoding="utf-8")
    probe = ("<script>window.addEventListener('load',()=>{const w=[...document.images]"
             ".map(i=>i.complete?i.naturalWidth:0);document.body.setAttribute("
             "'data-widths',w.join(','));});</script></body>")
    page = quick_out / "report_probe.html"
    page.write_text(html.replace("</body>", probe), encoding="utf-8")
    proc = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--virtual-time-budget=10000",
         "--dump-dom", page.as_uri()],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    m = re.search(r'data-widths="([^"]*)"', proc.stdout)
    assert m is not None, "the load handler did not run: " + proc.stdout[:500]
    widths = [int(w) for w in m.group(1).split(",") if w]
    assert len(widths) == 8  # figures 2-7, the cost/reliability frontier, the backtest's
    assert all(w > 0 for w in widths), widths
    assert "Table I" in proc.stdout


def test_exact_coverage_is_read_off_the_specs() -> None:
    """The report's statement on which N the exact form ran follows the Table II specs."""
    import dataclasses

    from wdrmpc.experiments import paper_experiments
    from wdrmpc.experiments._paper import _skip_exact
    from wdrmpc.experiments._reproduce import exact_coverage

    exps = paper_experiments()
    full = exact_coverage(exps, quick=False)
    assert "every N of the sweep (10, 30, 50, 100) on 38-bus" in full
    assert "N = 10, 30 on 94-bus (N = 50, 100 left out" in full
    assert "every N of the sweep (5) on 94-bus" in exact_coverage(exps, quick=True)
    # a different cap in the spec changes the statement with it
    capped = [dataclasses.replace(e, skip=_skip_exact(50, 10)) if e.name == "table2-38" else e
              for e in exps]
    assert "N = 10, 30, 50 on 38-bus (N = 100 left out" in exact_coverage(capped, quick=False)
