"""``wdrmpc.backtest``: every plan of a backtest on the same days, and its outputs."""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wdrmpc._io import write_atomic, write_json_atomic
from wdrmpc.backtest._figures import (
    plot_calendar,
    plot_daily_cost,
    plot_knob,
    plot_monthly_reliability,
)
from wdrmpc.backtest._loop import PlanRecord, rolling_bounds, run_plan, span_of
from wdrmpc.backtest._report import render_report
from wdrmpc.backtest._settings import PLANS, PROMISES, BacktestSettings
from wdrmpc.backtest._tables import comparison_table, monthly_table, wilson_interval
from wdrmpc.config import ScenarioConfig, config_to_dict, load_config

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from wdrmpc.data import DatedHistory, Scenario

__all__ = ["Backtest", "backtest"]


@dataclass(frozen=True, eq=False)
class Backtest:
    """The backtest of one scenario: a day table per plan, on the same days."""

    config: ScenarioConfig
    settings: BacktestSettings
    history: DatedHistory
    plans: dict[str, PlanRecord]
    span: tuple[str, str]
    wall_s: float
    _frames: dict[str, Any] = field(default_factory=dict, init=False, repr=False)

    def days(self, plan: str) -> pd.DataFrame:
        """One row per finished day of ``plan`` (docs/backtest.md lists the columns)."""
        if plan not in self._frames:
            self._frames[plan] = self.plans[plan].frame()
        return self._frames[plan].copy()

    def _ref(self, label: str) -> pd.DataFrame | None:
        return self.days(label) if label in self.plans else None

    def monthly(self, plan: str) -> pd.DataFrame:
        """Month by month: days, share held with its Wilson 95 % interval, cost and its
        premium over the per-row plan and the box on the same days, curtailment, hours."""
        return monthly_table(self.days(plan), per_row=self._ref("per-row"),
                             box=self._ref("box"))

    def comparison(self) -> pd.DataFrame:
        """Every plan on the days all of them finished."""
        return comparison_table({p: self.days(p) for p in self.plans})

    def summary(self) -> dict[str, Any]:
        """``backtest.json``: settings, span, the data's sources, and per plan its share
        of held days (Wilson 95 %), cost, soft days, time and, for the rolling guarantee,
        its bounds (docs/backtest.md, "The theorem")."""
        out: dict[str, Any] = {
            "format": "wdrmpc-backtest", "version": 1,
            "scenario": self.config.name, "case": self.config.case,
            "settings": self.settings.as_dict(), "span": list(self.span),
            "sources": dict(self.history.sources), "wall_s": self.wall_s, "plans": {},
            "config": config_to_dict(self.config),
        }
        for plan in self.plans:
            f = self.days(plan)
            n, held = len(f), int(f["held"].sum()) if len(f) else 0
            lo, hi = wilson_interval(held, n)
            rec: dict[str, Any] = {
                "description": PLANS[plan], "days": n, "held": held,
                "share_held": held / n if n else math.nan, "ci95": [lo, hi],
                "measured": ("share of realised days with no violation of any counted "
                             "family (each day its own PV and one EV draw, judged on the "
                             "plan's network model); ci95 is the Wilson interval as if the "
                             "days were independent (nominal: violations cluster with the "
                             "weather, and the rolling knob reacts to past days)"),
                "promise": PROMISES[plan],
                "cost": float(f["realised_cost"].sum()) if n else 0.0,
                "planned_cost": float(f["planned_cost"].sum()) if n else 0.0,
                "soft_days": int((f["soft_periods"] > 0).sum()) if n else 0,
                "time_s": float(f["time_s"].sum()) if n else 0.0,
            }
            if plan == "rolling" and n:
                rec["bounds"] = rolling_bounds(f, float(self.config.risk.beta),
                                               self.settings.step)
            out["plans"][plan] = rec
        return out

    def figures(self) -> dict[str, Figure]:
        """The backtest's figures by file name."""
        frames = {p: self.days(p) for p in self.plans}
        figs: dict[str, Figure] = {
            "monthly_reliability.png": plot_monthly_reliability(frames,
                                                                float(self.config.risk.beta)),
            "daily_cost.png": plot_daily_cost(frames),
        }
        for p, f in frames.items():
            figs[f"calendar_{p}.png"] = plot_calendar(f)
        if "rolling" in frames:
            figs["knob.png"] = plot_knob(frames["rolling"])
        return figs

    def save(self, out: str | os.PathLike[str]) -> list[Path]:
        """Per plan ``<plan>/days.csv``, ``<plan>/days.parquet`` and ``<plan>/monthly.csv``;
        ``comparison.csv``, the figures, ``report.html`` (all of it on one page) and,
        last, ``backtest.json``."""
        root = Path(out)
        root.mkdir(parents=True, exist_ok=True)
        written: list[Path] = []
        for p in self.plans:
            folder = root / p
            folder.mkdir(parents=True, exist_ok=True)
            frame, monthly = self.days(p), self.monthly(p)
            for name, writer in (("days.csv", functools.partial(_csv, frame)),
                                 ("days.parquet", frame.to_parquet),
                                 ("monthly.csv", functools.partial(_csv, monthly))):
                path = folder / name
                write_atomic(path, writer)
                written.append(path)
        comp = root / "comparison.csv"
        comparison = self.comparison()
        write_atomic(comp, functools.partial(_csv, comparison))
        written.append(comp)
        pictures: dict[str, Path] = {}
        for name, fig in self.figures().items():
            path = root / name
            write_atomic(path, functools.partial(_savefig, fig))
            written.append(path)
            pictures[name] = path
        body = _null_nan(json.loads(json.dumps(self.summary(), default=str)))
        page = root / "report.html"
        text = render_report(body, comparison, {p: self.monthly(p) for p in self.plans},
                             pictures)
        write_atomic(page, functools.partial(_text, text))
        written.append(page)
        summary = root / "backtest.json"
        write_json_atomic(summary, body)
        written.append(summary)
        return written


def _null_nan(obj: Any) -> Any:
    """``obj`` with every NaN as None: ``backtest.json`` is strict JSON (null)."""
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _null_nan(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_null_nan(v) for v in obj]
    return obj


def _text(text: str, path: Path) -> None:
    path.write_text(text, encoding="utf-8")


def _csv(frame: pd.DataFrame, path: Path) -> None:
    frame.to_csv(path, index=False)


def _savefig(fig: Figure, path: Path) -> None:
    fig.savefig(path, dpi=110, format="png")


def backtest(
    config: str | os.PathLike[str] | ScenarioConfig | Scenario = "paper-38bus",
    settings: BacktestSettings | None = None,
    *,
    out: str | os.PathLike[str] | None = None,
    progress: Callable[[str, dict[str, Any]], None] | None = None,
    history: DatedHistory | None = None,
    **overrides: Any,
) -> Backtest:
    """Run a rolling backtest: each plan of ``settings.plans`` over the span's days.

    Parameters
    ----------
    config : a built-in name, a TOML path, a config, or a loaded
        :class:`~wdrmpc.data.Scenario` (its network is reused; its single-day data are not).
    settings : BacktestSettings, default ``BacktestSettings()`` (the rolling guarantee,
        ``W = 30``, from the first day with a whole window to the year's last).
    out : folder of the outputs and of each plan's ``days.jsonl``: rerunning the same
        backtest into it resumes at the day after the last finished one.
    progress : called as ``(plan, record)`` after each day.
    history : the scenario's dated history, if the caller has read it already
        (:func:`~wdrmpc.data.dated_history` of the scenario's config and ``settings.year``).
    **overrides : ``wdrmpc run``'s overrides (``beta``, ``seed``, ...), applied first.

    Returns
    -------
    Backtest
    """
    from wdrmpc.config import with_overrides
    from wdrmpc.data import Scenario, dated_history, load_scenario

    t0 = time.perf_counter()
    settings = settings or BacktestSettings()
    if isinstance(config, Scenario):
        scenario = config
    else:
        cfg = config if isinstance(config, ScenarioConfig) else load_config(config)
        scenario = load_scenario(with_overrides(cfg, **overrides))
    if history is None:
        history = dated_history(scenario.config, year=settings.year)
    first, last = span_of(history, settings)
    root = None if out is None else Path(out)
    plans: dict[str, PlanRecord] = {}
    for plan in settings.plans:
        report = None if progress is None else functools.partial(progress, plan)
        plans[plan] = run_plan(scenario, history, plan, settings,
                               folder=None if root is None else root / plan, progress=report)
    result = Backtest(config=scenario.config, settings=settings, history=history,
                      plans=plans, span=(history.label(first), history.label(last)),
                      wall_s=time.perf_counter() - t0)
    if root is not None:
        result.save(root)
    return result
