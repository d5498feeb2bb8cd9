"""The rolling backtest: each day planned on the days behind it, then lived as it came.

For every day ``d`` of the span and every plan of :data:`~wdrmpc.backtest.PLANS`:

1. :func:`wdrmpc.data.day_scenario` builds the plan's data from the ``W`` days before
   ``d`` (forecast, static samples, support), day ``d``'s demand and price, and an EV
   history drawn from the model;
2. :func:`wdrmpc.run` plans and runs the closed loop on them, exactly as a single run
   does (calibration, tubes, screening, soft fallback), except that the rolling
   guarantee plans at its online knob instead of calibrating;
3. :func:`wdrmpc.evaluation.realised_day` lives the day: day ``d``'s own PV and one EV
   disturbance sequence; its loss (1: a violation) moves the rolling knob
   (:class:`~wdrmpc.joint.RollingRiskControl`) for day ``d + 1``.

Each finished day is one line appended to ``<out>/<plan>/days.jsonl`` (flushed and
synced): a killed backtest, rerun with the same settings, resumes at the day after the
last finished one and gives the same records (every stream is seeded by date).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc._io import write_atomic
from wdrmpc.backtest._settings import BacktestSettings, plan_config
from wdrmpc.config import Guarantee, ScenarioConfig, config_to_dict
from wdrmpc.errors import ConfigError, DataError

if TYPE_CHECKING:
    import pandas as pd

    from wdrmpc.data import DatedHistory, Scenario

__all__ = ["DAYS_FILE", "PlanRecord", "rolling_bounds", "run_plan", "span_of"]

DAYS_FILE = "days.jsonl"
_FORMAT = "wdrmpc-backtest-days"
_VERSION = 1


def span_of(history: DatedHistory, settings: BacktestSettings) -> tuple[int, int]:
    """``(first, last)`` day indices of the span (inclusive), checked against the history:
    a span outside it, or starting before a whole window, is a DataError naming the dates."""
    n = history.n_days
    first = settings.window if settings.start is None else history.day(settings.start)
    last = n - 1 if settings.end is None else history.day(settings.end)
    if last < first:
        raise DataError(f"the span {history.label(first)} .. {history.label(last)} is empty: "
                        "--end must not be before --start")
    history.window(first, settings.window)  # a named error if the history is too short
    return first, last


@dataclass(frozen=True, eq=False)
class PlanRecord:
    """One plan's backtest: a record per finished day, and where it resumed."""

    plan: str
    records: tuple[dict[str, Any], ...]
    resumed_at: int

    def frame(self) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame(list(self.records))


#: settings only the rolling plan reads: the other plans' folders do not depend on them
_ROLLING_ONLY = ("step", "theta_start")


def _fingerprint_body(cfg: ScenarioConfig, settings: BacktestSettings, plan: str
                      ) -> dict[str, Any]:
    """What a plan's days depend on: the config, the plan, the settings it reads (not the
    span's end, nor the list of plans) and the bytes of the user's data files."""
    skip = ("plans", "end", *(() if plan == "rolling" else _ROLLING_ONLY))
    files = {}
    for name in ("pv_csv", "demand", "price", "ev_csv"):
        value = getattr(cfg.data, name, None)
        if value is not None and Path(str(value)).is_file():
            files[name] = hashlib.sha256(Path(str(value)).read_bytes()).hexdigest()
    return {"config": config_to_dict(cfg), "plan": plan, "files": files,
            **{k: v for k, v in settings.as_dict().items() if k not in skip}}


def _fingerprint(body: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()


def _differences(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    """The keys (dotted) whose values differ between two fingerprint bodies."""
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key}")
    return out


def _nan(value: Any) -> Any:
    """A record's value as read back: null (a NaN written as JSON null) is NaN again."""
    return math.nan if value is None else value


def _read(path: Path, body: dict[str, Any], days: range, history: DatedHistory
          ) -> list[dict[str, Any]]:
    """The finished days of an earlier run with the same settings. A torn last line (a
    kill mid-write) is dropped and the file rewritten without it, so that later days are
    appended after whole lines; ConfigError if the file is another backtest's (naming
    what differs) or its days are not the span's."""
    if not path.is_file():
        return []
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines:
        return []
    try:
        head = json.loads(lines[0])
    except json.JSONDecodeError:
        head = {}
    if head.get("format") != _FORMAT or head.get("fingerprint") != _fingerprint(body):
        what = _differences(head.get("body") or {}, body) if head.get("body") else []
        named = f" ({', '.join(what[:8])} differ)" if what else ""
        raise ConfigError(f"{path} holds another backtest{named}: give another --out "
                          "folder, or delete it to start again")
    out: list[dict[str, Any]] = []
    for line in lines[1:]:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            break  # the last line was being written when the run was killed
        out.append({k: _nan(v) for k, v in rec.items()})
    if len(out) < len(lines) - 1:  # cut the torn line before anything is appended
        keep = lines[: len(out) + 1]
        write_atomic(path, lambda tmp: tmp.write_text("\n".join(keep) + "\n",
                                                      encoding="utf-8"))
    out = [r for r in out if history.day(r["date"]) <= days[-1]] if len(days) else []
    for i, r in enumerate(out):
        if i >= len(days) or history.day(r["date"]) != days[i]:
            want = history.label(days[i]) if i < len(days) else "none"
            raise ConfigError(f"{path}: finished day {i + 1} is {r['date']}, the span's is "
                              f"{want} (another --start or --stride?): give another --out "
                              "folder")
    return out


def _append(path: Path, obj: dict[str, Any]) -> None:
    clean = {k: (None if isinstance(v, float) and math.isnan(v) else v)
             for k, v in obj.items()}  # JSON has no NaN: null
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(clean, allow_nan=False) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _first_theta(scenario: Scenario, cfg: ScenarioConfig, settings: BacktestSettings) -> float:
    """The rolling knob before the first day: ``theta_start``, or the cross-validated
    calibration's choice on the first day's window (the days before the span; a start,
    not a promise: the rolling bound holds from any start)."""
    if settings.theta_start is not None:
        return float(settings.theta_start)
    from wdrmpc.joint import JointPlanner, calibrate_knob, fixed_radius, theta_of

    risk = cfg.risk
    fixed = fixed_radius(cfg)  # the ladder the day's plan moves on (SAA: the level's)
    planner = JointPlanner(cfg, scenario.network, scenario.data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = calibrate_knob(planner, beta=risk.beta, guarantee=Guarantee.CROSS_VALIDATED,
                             epsilon=fixed, folds=risk.folds, seed=cfg.seed)
    return theta_of(cal.chosen)


def _record(plan: str, lived: Any, result: Any, theta: float | None, outcome: Any,
            wall_s: float, beta: float, window: int, caught: list[str],
            dt_h: float) -> dict[str, Any]:
    s = result.summary
    risk = s.risk
    date = np.datetime64(lived.date, "D")
    rec: dict[str, Any] = {
        "date": lived.date, "month": int(str(date)[5:7]), "label": plan, "beta": beta,
        "window_days": window,
        "theta": float("nan") if theta is None else float(theta),
        "theta_next": float("nan"),
        "epsilon_used": float(risk.epsilon_used),
        "level_used": float("nan") if risk.level_used is None else float(risk.level_used),
        "box": bool(risk.box) if risk.box is not None else False,
        "planned_cost": float(s.cost.total), "realised_cost": float(outcome.cost["total"]),
        "held": bool(outcome.held),
    }
    for name, amount in outcome.worst.items():
        rec[f"held_{name}"] = bool(outcome.held_family(name))
        rec[f"worst_{name}"] = float(amount)
    rec.update({
        "violation_hours": float(np.count_nonzero(outcome.violation_slots) * dt_h),
        "curtailment_mwh": float(outcome.curtailment_mwh),
        "soft_periods": len(s.periods.soft),
        "estimate_joint": float(s.reliability.joint), "ev_draws": int(s.n_tests),
        "time_s": float(wall_s),
        "warning": caught[0] if caught else "",
    })
    return rec


def run_plan(
    scenario: Scenario,
    history: DatedHistory,
    plan: str,
    settings: BacktestSettings,
    *,
    folder: Path | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> PlanRecord:
    """Backtest one plan over the span; resumes from ``folder/days.jsonl`` if there.

    ``progress(record)`` is called after every day (restored ones included).
    """
    from wdrmpc.data import Scenario as _Scenario
    from wdrmpc.data import day_scenario
    from wdrmpc.evaluation import FewTestDaysWarning, realised_day
    from wdrmpc.joint import RollingRiskControl
    from wdrmpc.runner import run

    first, last = span_of(history, settings)
    cfg = plan_config(scenario.config, plan, settings)
    rolling = plan == "rolling"
    rrc = RollingRiskControl(beta=cfg.risk.beta, step=settings.step) if rolling else None
    path = None if folder is None else folder / DAYS_FILE
    body = _fingerprint_body(cfg, settings, plan)
    days = range(first, last + 1, settings.stride)
    done = _read(path, body, days, history) if path is not None else []
    if path is not None and not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        _append(path, {"format": _FORMAT, "version": _VERSION,
                       "fingerprint": _fingerprint(body), "plan": plan,
                       "body": json.loads(json.dumps(body, default=str))})
    for r in done:
        if progress is not None:
            progress(r)
    theta: float | None = None
    if rolling:
        theta = float(done[-1]["theta_next"]) if done else None
    records = list(done)
    for d in days[len(done):]:
        t0 = time.perf_counter()
        lived = day_scenario(cfg, history, d, settings.window)
        day = _Scenario(config=cfg, network=scenario.network, data=lived.data,
                        rng_state=lived.evaluation_rng(cfg.seed).bit_generator.state)
        if rolling and theta is None:
            theta = _first_theta(day, cfg, settings)
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            # the day's run is judged on the day itself (one test day), as a backtest means
            warnings.simplefilter("ignore", FewTestDaysWarning)
            result = run(day, ac_scenarios=0, knob=theta if rolling else None)
        # the day's own PV against the forecast the deployed plan was made on (a confident
        # plan is planned on its fit days: another forecast than the window's)
        xi = lived.pv_errors
        if result.data is not lived.data:
            xi = (np.asarray(lived.data.pv_forecast_mw) + xi
                  - np.asarray(result.data.pv_forecast_mw))
        outcome = realised_day(result.loop, lived.disturbance, xi)
        rec = _record(plan, lived, result, theta, outcome, time.perf_counter() - t0,
                      cfg.risk.beta, settings.window, [str(w.message) for w in seen],
                      float(history.dt_h))
        if rrc is not None and theta is not None:
            theta = rrc.update(theta, 0.0 if outcome.held else 1.0)
            rec["theta_next"] = theta
        if path is not None:
            _append(path, rec)
        records.append(rec)
        if progress is not None:
            progress(rec)
    return PlanRecord(plan=plan, records=tuple(records), resumed_at=len(done))


def rolling_bounds(frame: pd.DataFrame, beta: float, step: float) -> dict[str, float]:
    """The rolling guarantee's bounds on its own record (docs/backtest.md): the share of
    violated days, the bound (1) the record proves, the bound (2) fixed in advance, and
    the days planned at the box that failed (where (2) does not hold)."""
    from wdrmpc.joint import THETA_BOX, RollingRiskControl

    rrc = RollingRiskControl(beta=beta, step=step)
    n = len(frame)
    if n == 0:
        return {"days": 0}
    th = frame["theta"].to_numpy(float)
    nxt = frame["theta_next"].to_numpy(float)
    viol = ~frame["held"].to_numpy(bool)
    box_failed = int(np.count_nonzero(viol & (th >= THETA_BOX)))
    return {"days": n, "share_violated": float(viol.mean()),
            "bound_realised": rrc.realised_bound(n, th[0], nxt[-1]),
            "bound_in_advance": rrc.bound(n, th[0]) if box_failed == 0 else math.nan,
            "box_days_failed": box_failed}
