"""A fleet: one backtest spec over many feeders, on the sweep engine (resumable).

The spec (TOML)::

    feeders = ["paper-38bus", "paper-94bus", "configs/"]  # names, TOML paths, folders
    [backtest]        # wdrmpc.backtest.BacktestSettings' fields
    window = 30
    plans = ["rolling", "per-row", "box"]
    end = "2025-12-31"

Each (feeder, plan) is one task of :func:`~wdrmpc.sweep.run_points` (a plan's days run in
order: the rolling knob carries from day to day); it appends its days to
``<out>/<feeder>/<plan>/days.jsonl`` as the single backtest does, so a killed fleet, rerun,
skips the finished tasks and resumes each unfinished one at its last finished day. When
every task of a feeder has finished, its outputs are written to ``<out>/<feeder>/`` as
``wdrmpc backtest`` writes them, and ``<out>/fleet.csv`` holds one row per feeder and plan.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wdrmpc.backtest import BacktestSettings
from wdrmpc.errors import ConfigError
from wdrmpc.sweep._engine import run_points
from wdrmpc.sweep._spec import read_spec_file

__all__ = ["FleetResult", "FleetSpec", "load_fleet", "run_fleet"]


@dataclass(frozen=True)
class FleetSpec:
    """The feeders (built-in names or TOML paths) and the backtest each one runs."""

    feeders: tuple[str, ...]
    settings: BacktestSettings

    def names(self) -> tuple[str, ...]:
        """A folder name per feeder: its built-in name or its file's stem (unique)."""
        out = tuple(Path(f).stem if f.endswith(".toml") else f for f in self.feeders)
        if len(set(out)) != len(out):
            raise ConfigError(f"the fleet's feeders {list(self.feeders)} give one folder name "
                              "twice; rename a config file")
        return out


def _expand(entry: str, root: Path) -> list[str]:
    from wdrmpc.config import BUILTIN_CONFIGS

    if entry in BUILTIN_CONFIGS:
        return [entry]
    path = (root / entry) if not Path(entry).is_absolute() else Path(entry)
    if path.is_dir():
        found = sorted(str(p) for p in path.glob("*.toml"))
        if not found:
            raise ConfigError(f"fleet feeder folder {str(path)!r} holds no *.toml config")
        return found
    if path.is_file():
        return [str(path)]
    raise ConfigError(f"fleet feeder {entry!r} is neither a built-in config "
                      f"({', '.join(BUILTIN_CONFIGS)}), a TOML file nor a folder of them")


def load_fleet(spec: str | os.PathLike[str] | FleetSpec) -> FleetSpec:
    """Read and check a fleet spec (module docstring)."""
    if isinstance(spec, FleetSpec):
        return spec
    path = Path(spec)
    data = read_spec_file(path, "fleet spec")
    unknown = set(data) - {"feeders", "backtest"}
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {sorted(unknown)}; a fleet spec has "
                          "'feeders' and a [backtest] table")
    feeders = data.get("feeders")
    if not isinstance(feeders, list) or not feeders or not all(
            isinstance(f, str) for f in feeders):
        raise ConfigError(f"{path}: 'feeders' must be a non-empty list of config names, "
                          "TOML paths or folders")
    table = dict(data.get("backtest", {}))
    fields = set(BacktestSettings.__dataclass_fields__)
    bad = set(table) - fields
    if bad:
        raise ConfigError(f"{path}: [backtest] has unknown key(s) {sorted(bad)} "
                          f"(allowed: {', '.join(sorted(fields))})")
    if "plans" in table:
        table["plans"] = tuple(table["plans"])
    expanded = [f for entry in feeders for f in _expand(entry, path.parent)]
    fleet = FleetSpec(feeders=tuple(expanded), settings=BacktestSettings(**table))
    fleet.names()
    return fleet


def _task(config: Any, overrides: dict[str, Any]) -> dict[str, Any]:
    """Worker body: one plan of one feeder, its days appended to its folder."""
    from wdrmpc.backtest import run_plan
    from wdrmpc.config import load_config
    from wdrmpc.data import dated_history, load_scenario

    settings = BacktestSettings(**overrides["settings"])
    scenario = load_scenario(load_config(config))
    history = dated_history(scenario.config, year=settings.year)
    rec = run_plan(scenario, history, overrides["plan"], settings,
                   folder=Path(overrides["folder"]))
    return {"feeder": overrides["feeder"], "plan": overrides["plan"],
            "days": len(rec.records), "resumed_at": rec.resumed_at}


@dataclass(frozen=True)
class FleetResult:
    """What :func:`run_fleet` did: the engine's report and the fleet table's path."""

    report: Any
    table: Path
    feeders_written: tuple[str, ...]
    #: ``"<feeder> <plan>"`` of every plan with a soft-fallback day
    soft: tuple[str, ...] = ()


def _cost(config: Any, plan: str) -> float:
    """A rough relative cost of one plan of one feeder per day, from its config alone:
    the slots solved, three times more on a three-phase feeder, ten times more for the
    calibrating plans (about 40 fold closed loops a day)."""
    from wdrmpc.config import load_config
    from wdrmpc.network import available_feeders

    cfg = load_config(config)
    case = str(cfg.case)
    phase = 3.0 if case in available_feeders() or case.startswith("dss:") else 1.0
    per_day = int(cfg.time.periods) * (int(cfg.time.periods) + int(cfg.time.horizon))
    return per_day * phase * (10.0 if plan in ("marginal", "confident", "cross-validated")
                              else 1.0)


def _outputs(config: Any, overrides: dict[str, Any]) -> dict[str, Any]:
    """Worker body: one feeder's outputs, from its plans' finished days (read back, none
    computed), and its row per plan of the fleet table."""
    from wdrmpc.backtest import backtest

    settings = BacktestSettings(**overrides["settings"])
    res = backtest(config, settings, out=Path(overrides["folder"]))
    rows = []
    for plan, rec in res.summary()["plans"].items():
        lo, hi = rec["ci95"]
        rows.append({"feeder": overrides["feeder"], "plan": plan, "days": rec["days"],
                     "held": rec["held"], "share_held": rec["share_held"], "ci_low": lo,
                     "ci_high": hi, "cost": rec["cost"], "soft_days": rec["soft_days"],
                     "time_s": rec["time_s"]})
    return {"rows": rows}


def run_fleet(spec: str | os.PathLike[str] | FleetSpec, out: str | os.PathLike[str], *,
              scheduler: str | None = None, n_workers: int | None = None,
              progress: bool = False,
              on_task: Callable[[str], None] | None = None) -> FleetResult:
    """Run every (feeder, plan) of the fleet on dask, then each feeder's outputs (tables,
    figures, report) as tasks of their own on the same cluster. ``on_task(line)``: one
    line per finished task, naming its feeder and plan and how many of the feeder's
    plans are done."""
    import pandas as pd

    from wdrmpc.sweep._engine import connect

    fleet = load_fleet(spec)
    root = Path(out)
    settings = fleet.settings
    as_dict = {**settings.as_dict(), "plans": tuple(settings.plans)}
    # the settings' hash in each task's id: a rerun with other settings (a longer span, say)
    # is new work for the engine, which resumes each plan at its last finished day
    tag = hashlib.sha256(json.dumps(as_dict, sort_keys=True, default=str).encode()
                         ).hexdigest()[:8]
    pairs = list(zip(fleet.feeders, fleet.names(), strict=True))
    tasks = [(f"{name}.{plan}.{tag}", config, {
        "feeder": name, "plan": plan, "settings": as_dict, "folder": str(root / name / plan)})
        for config, name in pairs for plan in settings.plans]
    # the longest first (LPT): a worker that takes a short task last does not idle while
    # another finishes two long ones
    tasks.sort(key=lambda t: -_cost(t[1], str(t[2]["plan"])))
    workers = n_workers or max(1, min(os.cpu_count() or 1, len(tasks)))
    left = {name: len(settings.plans) for _, name in pairs}

    def finished(pid: str, summary: dict[str, Any]) -> None:
        if on_task is None or "feeder" not in summary:
            return
        left[summary["feeder"]] -= 1
        n = len(settings.plans)
        on_task(f"{summary['feeder']}: {summary['plan']} finished, {summary['days']} days "
                f"(resumed at day {summary['resumed_at']}); {n - left[summary['feeder']]} "
                f"of the feeder's {n} plans done")

    with connect(scheduler, None, workers) as client:
        report = run_points(tasks, root, client=client, runner=_task, progress=progress,
                            description="fleet tasks", on_point=finished)
        ready = [(config, name) for config, name in pairs
                 if all(f"{name}.{p}.{tag}" in report.summaries for p in settings.plans)]
        outputs = run_points(
            [(f"{name}.outputs.{tag}", config, {"feeder": name, "settings": as_dict,
                                                "folder": str(root / name)})
             for config, name in ready],
            root, client=client, runner=_outputs, progress=progress,
            description="fleet outputs")
    rows, written = [], []
    for _, name in ready:  # a feeder whose task failed waits for the rerun
        done = outputs.summaries.get(f"{name}.outputs.{tag}")
        if done is not None:
            written.append(name)
            rows += done["rows"]
    table = root / "fleet.csv"
    pd.DataFrame(rows).to_csv(table, index=False)
    soft = tuple(f"{r['feeder']} {r['plan']}" for r in rows if r["soft_days"])
    errors = {**report.errors, **outputs.errors}
    return FleetResult(report=dataclasses.replace(report, errors=errors), table=table,
                       feeders_written=tuple(written), soft=soft)
