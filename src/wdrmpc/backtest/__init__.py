"""A year of operation: the rolling backtest, day after day (docs/backtest.md).

A stage after the runner. For each day of a span of dated days, each plan is made on the
``W`` days just before it (:func:`wdrmpc.data.day_scenario`), run by :func:`wdrmpc.run`,
and lived against the day as it came (:func:`wdrmpc.evaluation.realised_day`); the
rolling guarantee moves its knob from the realised days
(:class:`wdrmpc.joint.RollingRiskControl`). :func:`backtest` runs every plan on the same
days and writes the day tables, the monthly tables, the comparison and the figures.
"""

from __future__ import annotations

from wdrmpc.backtest._cli import backtest_cmd
from wdrmpc.backtest._figures import (
    plot_calendar,
    plot_daily_cost,
    plot_knob,
    plot_monthly_reliability,
)
from wdrmpc.backtest._loop import DAYS_FILE, PlanRecord, rolling_bounds, run_plan, span_of
from wdrmpc.backtest._run import Backtest, backtest
from wdrmpc.backtest._settings import PLANS, PROMISES, BacktestSettings, plan_config
from wdrmpc.backtest._tables import (
    comparison_table,
    mcnemar_p,
    monthly_table,
    rolling_violation_share,
    wilson_interval,
)

__all__ = [
    "DAYS_FILE",
    "PLANS",
    "PROMISES",
    "Backtest",
    "BacktestSettings",
    "PlanRecord",
    "backtest",
    "backtest_cmd",
    "comparison_table",
    "mcnemar_p",
    "monthly_table",
    "plan_config",
    "plot_calendar",
    "plot_daily_cost",
    "plot_knob",
    "plot_monthly_reliability",
    "rolling_bounds",
    "rolling_violation_share",
    "run_plan",
    "span_of",
    "wilson_interval",
]
