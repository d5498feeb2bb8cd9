"""What a backtest runs: the span, the window, the plans compared, the online step."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from wdrmpc.config import (
    Allocation,
    Guarantee,
    Method,
    ScenarioConfig,
    Target,
    with_overrides,
)
from wdrmpc.errors import ConfigError

__all__ = ["PLANS", "PROMISES", "BacktestSettings", "plan_config"]

#: the plans a backtest can compare on the same days, by label
PLANS: dict[str, str] = {
    "rolling": "joint target, rolling risk control: the knob moved online by the realised days",
    "marginal": "joint target, the marginal calibration (split conformal) on each day's window",
    "cross-validated": "joint target, the cross-validated calibration on each day's window",
    "confident": "joint target, the confident calibration on each day's window",
    "per-row": "the paper's per-row DR-CVaR plan (target individual, radius 0.001 MW)",
    "box": "the support box (joint target, robust allocation)",
    "deterministic": "the perfect-forecast reference (no margins)",
}

#: what each plan promises about the days it plans (docs/backtest.md)
PROMISES: dict[str, str] = {
    "rolling": "the long-run share of violated days is at most 1 - beta plus a slack of "
               "order 1/(gamma T), on every sequence of days (a theorem: bound (1) from the "
               "knob's record, bound (2) in advance if every day at the box holds)",
    "marginal": "P(the day holds) >= beta on average over exchangeable calibration days and "
                "day (split conformal risk control, a theorem for exchangeable days); the "
                "window's days are not exchangeable with the day under the seasons' drift",
    "cross-validated": "a cross-validated estimate of the plan's reliability; no finite-sample "
                       "guarantee; valid when the plan is stable across folds (and the "
                       "window's days are not exchangeable with the day under drift)",
    "confident": "P(the day holds | data) >= beta on a share risk.confidence of draws of "
                 "exchangeable days; under drift the days are not exchangeable",
    "per-row": "each uncertain row at level beta (the paper's reading): nothing about the day",
    "box": "every row over the support of the window's errors: the day holds unless its "
           "errors leave that support or a period falls back to the soft problem",
    "deterministic": "none: the perfect-forecast reference",
}


@dataclass(frozen=True)
class BacktestSettings:
    """A backtest's settings (``wdrmpc backtest`` options; docs/backtest.md).

    Attributes
    ----------
    window : int
        ``W``: the training days just before each day (30 and 100 are both in use).
    start, end : str or None
        First and last day (ISO dates, inclusive); None: the first day with a whole
        window before it, and the history's last day.
    year : int or None
        The calendar year the built-in typical year is dated in (non-leap; None: 2025;
        SimBench profiles are 2016's).
    plans : tuple of str
        Labels of :data:`PLANS`, each run on the same days (default: the rolling
        guarantee, the paper's per-row plan and the box, as ``wdrmpc backtest``).
    step : float
        The rolling guarantee's ``gamma`` (ladder steps per unit of loss).
    theta_start : float or None
        The rolling knob before the first day; None: the marginal calibration's choice on
        the first day's window (read from the days before the span only).
    ev_draws : int
        Extra EV disturbance draws per day on the day's own PV, for the day's estimate
        (the realised day is one more draw of its own).
    stride : int
        Plan every ``stride``-th day of the span (1: every day). Each day of the other
        plans depends on no other day, so a stride samples the same year at a fraction
        of the time; the rolling knob learns from every day and needs 1.
    """

    window: int = 30
    start: str | None = None
    end: str | None = None
    year: int | None = None
    plans: tuple[str, ...] = ("rolling", "per-row", "box")
    step: float = 2.0
    theta_start: float | None = None
    ev_draws: int = 100
    stride: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 2:
            raise ConfigError(f"the training window = {self.window!r} days must be a whole "
                              "number >= 2 (--window 30)")
        if not self.plans:
            raise ConfigError(f"a backtest needs at least one plan: one or more of {list(PLANS)}")
        bad = [p for p in self.plans if p not in PLANS]
        if bad:
            raise ConfigError(f"unknown plan(s) {bad} (--plans): choose among {list(PLANS)}")
        if len(set(self.plans)) != len(self.plans):
            raise ConfigError(f"plans {list(self.plans)} name one twice")
        if not (math.isfinite(self.step) and self.step > 0):
            raise ConfigError(f"the rolling step = {self.step!r} must be a number > 0 "
                              "(--step 2)")
        if self.theta_start is not None and not math.isfinite(self.theta_start):
            raise ConfigError(f"theta_start = {self.theta_start!r} must be a finite number")
        if isinstance(self.ev_draws, bool) or not isinstance(self.ev_draws, int) \
                or self.ev_draws < 1:
            raise ConfigError(f"ev_draws = {self.ev_draws!r} must be a whole number >= 1 "
                              "(--ev-draws 100)")

        if isinstance(self.stride, bool) or not isinstance(self.stride, int) \
                or self.stride < 1:
            raise ConfigError(f"stride = {self.stride!r} must be a whole number >= 1 "
                              "(--stride 1: every day)")
        if self.stride > 1 and "rolling" in self.plans:
            raise ConfigError(f"--stride {self.stride} skips days, but the rolling guarantee "
                              "learns from every realised day: run it with --stride 1, and "
                              "the other plans with a stride into another --out")

    def as_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(self).items()}


def plan_config(config: ScenarioConfig, plan: str, settings: BacktestSettings
                ) -> ScenarioConfig:
    """The scenario's config for one plan of a backtest: the day's estimate over
    ``ev_draws`` EV draws in one round, and the plan's target, guarantee or method."""
    from wdrmpc.errors import ConfigError as _ConfigError

    cfg = with_overrides(config, tests=int(settings.ev_draws), rounds=1)
    risk = cfg.risk
    if cfg.method is Method.DETERMINISTIC and plan not in ("deterministic", "per-row"):
        raise _ConfigError(f"the {plan!r} plan moves the plan's margins, and the config's "
                           "method 'deterministic' has none: set method = 'wdr-mpc' (or "
                           "another) in the config, or run the 'deterministic' plan")
    if plan == "per-row":
        risk = dataclasses.replace(risk, target=Target.INDIVIDUAL,
                                   allocation=Allocation.CONFORMAL,
                                   guarantee=Guarantee.MARGINAL,
                                   epsilon=0.001 if isinstance(risk.epsilon, str)
                                   else risk.epsilon)
        return dataclasses.replace(cfg, risk=risk)
    if plan == "deterministic":
        return dataclasses.replace(cfg, method=Method.DETERMINISTIC)
    if plan == "box":
        return dataclasses.replace(cfg, risk=dataclasses.replace(
            risk, target=Target.JOINT, allocation=Allocation.ROBUST,
            guarantee=Guarantee.MARGINAL))
    guarantee = Guarantee(plan)
    return dataclasses.replace(cfg, risk=dataclasses.replace(
        risk, target=Target.JOINT, allocation=Allocation.CONFORMAL, guarantee=guarantee))
