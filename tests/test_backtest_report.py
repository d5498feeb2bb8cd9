"""The backtest's tables and figures on synthetic day frames with known counts and costs."""

from __future__ import annotations

import io
import math
from collections.abc import Iterable
from typing import Any

import numpy as np
import pandas as pd
import pytest

from wdrmpc.backtest._figures import (
    COLOURS,
    plot_calendar,
    plot_daily_cost,
    plot_knob,
    plot_monthly_reliability,
)
from wdrmpc.backtest._tables import (
    COMPARISON_COLUMNS,
    MONTHLY_COLUMNS,
    comparison_table,
    families,
    monthly_table,
    rolling_violation_share,
    wilson_interval,
)
from wdrmpc.errors import DataError

Z = 1.959963984540054


def make_days(label: str = "rolling", n: int = 90, start: str = "2025-01-01",
              violated: Iterable[int] = range(0, 90, 10), cost: float | None = None,
              soft: Iterable[int] = (), theta: bool = True) -> pd.DataFrame:
    """``n`` days from ``start``: day ``i`` costs ``cost`` (or 100 + i), is violated for
    ``i`` in ``violated`` (the soc family fails then) and soft for ``i`` in ``soft``."""
    dates = pd.date_range(start, periods=n, freq="D")
    i = np.arange(n)
    bad = np.isin(i, list(violated))
    soft_days = np.isin(i, list(soft))
    return pd.DataFrame({
        "date": dates.strftime("%Y-%m-%d"),
        "month": dates.month,
        "label": label,
        "beta": 0.9,
        "window_days": 30,
        "theta": 0.5 + 0.01 * i if theta else np.nan,
        "theta_next": 0.51 + 0.01 * i if theta else np.nan,
        "epsilon_used": 0.02,
        "level_used": np.nan,
        "box": label == "box",
        "planned_cost": 100.0,
        "realised_cost": float(cost) if cost is not None else 100.0 + i,
        "held": ~bad,
        "held_soc": ~bad,
        "worst_soc": np.where(bad, 0.1, -0.1),
        "held_voltage": True,
        "worst_voltage": -0.01,
        "violation_hours": np.where(bad, 2, 0),
        "curtailment_mwh": 0.5,
        "soft_periods": np.where(soft_days, 3, 0),
        "estimate_joint": 0.95,
        "ev_draws": 200,
        "time_s": 1.5,
    })


# --- wilson_interval ---------------------------------------------------------------------

def _wilson_by_hand(k: int, n: int, z: float = Z) -> tuple[float, float]:
    # the equivalent closed form (2k + z^2 -+ z sqrt(z^2 + 4k(n-k)/n)) / (2 (n + z^2))
    root = z * math.sqrt(z * z + 4.0 * k * (n - k) / n)
    return ((2 * k + z * z - root) / (2 * (n + z * z)),
            (2 * k + z * z + root) / (2 * (n + z * z)))


def test_wilson_matches_a_hand_computation() -> None:
    lo, hi = wilson_interval(45, 50)
    hand = _wilson_by_hand(45, 50)
    assert lo == pytest.approx(hand[0], abs=1e-12)
    assert hi == pytest.approx(hand[1], abs=1e-12)
    assert (lo, hi) == pytest.approx((0.786398, 0.956524), abs=1e-6)
    assert wilson_interval(7, 20, z=1.0) == pytest.approx(_wilson_by_hand(7, 20, 1.0))


def test_wilson_edges() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0
    assert hi == pytest.approx(_wilson_by_hand(0, 10)[1])
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0
    assert lo == pytest.approx(_wilson_by_hand(10, 10)[0])
    for bad in ((-1, 5), (6, 5), (0, -1)):
        with pytest.raises(DataError, match="0 <= k <= n"):
            wilson_interval(*bad)


# --- monthly_table ---------------------------------------------------------------------

def test_monthly_counts_and_year_row() -> None:
    t = monthly_table(make_days(soft=(5, 40)))
    assert list(t.columns) == [*MONTHLY_COLUMNS, "held_soc", "held_voltage"]
    assert list(t["month"]) == [1, 2, 3, "year"]
    # violated: days 0, 10, ..., 80 -> Jan {0,10,20,30}, Feb {40,50}, Mar {60,70,80}
    assert list(t["days"]) == [31, 28, 31, 90]
    assert list(t["held"]) == [27, 26, 28, 81]
    assert list(t["held_soc"]) == [27, 26, 28, 81]
    assert list(t["held_voltage"]) == [31, 28, 31, 90]
    assert t["share_held"].tolist() == pytest.approx([27 / 31, 26 / 28, 28 / 31, 0.9])
    year = t.iloc[-1]
    assert (year["ci_low"], year["ci_high"]) == pytest.approx(_wilson_by_hand(81, 90))
    assert t["cost"].tolist() == pytest.approx([
        sum(100 + i for i in range(31)), sum(100 + i for i in range(31, 59)),
        sum(100 + i for i in range(59, 90)), sum(100 + i for i in range(90))])
    assert list(t["violation_hours"]) == [8, 4, 6, 18]
    assert t["curtailment_mwh"].tolist() == pytest.approx([15.5, 14.0, 15.5, 45.0])
    assert list(t["soft_days"]) == [1, 1, 0, 2]
    assert (t["beta"] == 0.9).all()
    assert t["premium_vs_per_row_pct"].isna().all()
    assert t["premium_vs_box_pct"].isna().all()


def test_monthly_premiums_on_the_common_dates_only() -> None:
    days = make_days()
    # the per-row run covers 2025-02-15 .. 2025-04-30 at 100 $ a day: 14 February days and
    # all of March in common; the box covers everything at 200 $ a day
    per_row = make_days("per-row", n=75, start="2025-02-15", cost=100.0)
    box = make_days("box", n=121, start="2024-12-01", cost=200.0)
    t = monthly_table(days, per_row=per_row, box=box).set_index("month")
    assert math.isnan(t.loc[1, "premium_vs_per_row_pct"])
    feb = range(45, 59)
    assert t.loc[2, "premium_vs_per_row_pct"] == pytest.approx(
        (sum(100 + i for i in feb) / (100.0 * 14) - 1) * 100)
    assert t.loc[3, "premium_vs_per_row_pct"] == pytest.approx(
        (sum(100 + i for i in range(59, 90)) / (100.0 * 31) - 1) * 100)
    assert t.loc["year", "premium_vs_per_row_pct"] == pytest.approx(
        (sum(100 + i for i in range(45, 90)) / (100.0 * 45) - 1) * 100)
    # the cost column still sums every day of the month
    assert t.loc[2, "cost"] == pytest.approx(sum(100 + i for i in range(31, 59)))
    assert t.loc["year", "premium_vs_box_pct"] == pytest.approx(
        (sum(100 + i for i in range(90)) / (200.0 * 90) - 1) * 100)


def test_monthly_nan_handling() -> None:
    days = make_days(n=31)
    days.loc[3, "realised_cost"] = np.nan
    ref = make_days("per-row", n=31, cost=100.0)
    t = monthly_table(days, per_row=ref, box=make_days("box", n=31, cost=0.0))
    jan = t.iloc[0]
    # the NaN day is skipped in the sum and left out of the premium on both sides
    assert jan["cost"] == pytest.approx(sum(100 + i for i in range(31)) - 103)
    assert jan["premium_vs_per_row_pct"] == pytest.approx(
        ((sum(100 + i for i in range(31)) - 103) / 3000.0 - 1) * 100)
    assert math.isnan(jan["premium_vs_box_pct"])  # zero reference cost
    # no common date at all
    late = make_days("per-row", n=10, start="2026-01-01")
    assert monthly_table(days, per_row=late)["premium_vs_per_row_pct"].isna().all()
    # a run whose beta is NaN and whose costs are all NaN
    blank = make_days(n=5).assign(realised_cost=np.nan, beta=np.nan)
    row = monthly_table(blank).iloc[-1]
    assert math.isnan(row["cost"])
    assert math.isnan(row["beta"])


def test_monthly_order_follows_the_days_and_sorts_them() -> None:
    days = make_days(n=92, start="2025-11-15")
    shuffled = days.sample(frac=1.0, random_state=0)
    t = monthly_table(shuffled)
    assert list(t["month"]) == [11, 12, 1, 2, "year"]
    assert list(t["days"]) == [16, 31, 31, 14, 92]


def test_empty_and_malformed_frames() -> None:
    t = monthly_table(make_days(n=0))
    assert list(t["month"]) == ["year"]
    assert t.iloc[0]["days"] == 0
    assert math.isnan(t.iloc[0]["share_held"])
    assert (t.iloc[0]["ci_low"], t.iloc[0]["ci_high"]) == (0.0, 1.0)
    with pytest.raises(DataError, match="realised_cost"):
        monthly_table(make_days().drop(columns="realised_cost"))
    days = make_days(n=5)
    with pytest.raises(DataError, match="repeat"):
        monthly_table(pd.concat([days, days.iloc[:1]]))
    with pytest.raises(DataError, match="ISO"):
        monthly_table(days.assign(date="yesterday"))
    held = days.astype({"held": object})
    held.loc[2, "held"] = None
    with pytest.raises(DataError, match="missing"):
        monthly_table(held)


def test_families_come_from_the_column_names() -> None:
    days = make_days(n=3).assign(held_substation=True)
    assert families(days) == ["soc", "voltage", "substation"]
    assert families(days.drop(columns=["held_soc", "held_voltage", "held_substation"])) == []


# --- rolling_violation_share -----------------------------------------------------------

def test_rolling_violation_share() -> None:
    # days 0..59 all violated (the warm-up), then 70..75 and 100..102 violated, 130 days
    violated = [*range(60), *range(70, 76), *range(100, 103)]
    days = make_days(n=130, violated=violated)
    assert rolling_violation_share(days) == pytest.approx(9 / 60)
    assert rolling_violation_share(days, window=10, skip=60) == pytest.approx(0.6)
    assert rolling_violation_share(days, window=10, skip=76) == pytest.approx(0.3)
    assert rolling_violation_share(days, window=60, skip=0) == 1.0
    # the last window that fits starts at 130 - 60 = 70; one more day of skip: none
    assert rolling_violation_share(days, window=60, skip=70) == pytest.approx(9 / 60)
    assert math.isnan(rolling_violation_share(days, window=60, skip=71))
    assert rolling_violation_share(days.iloc[::-1], window=10, skip=60) == pytest.approx(0.6)
    assert math.isnan(rolling_violation_share(make_days(n=100)))
    with pytest.raises(DataError, match="window"):
        rolling_violation_share(days, window=0)
    with pytest.raises(DataError, match="skip"):
        rolling_violation_share(days, skip=-1)


# --- comparison_table -------------------------------------------------------------------

def test_comparison_on_the_shared_dates() -> None:
    runs = {
        "rolling": make_days(),  # 2025-01-01 .. 2025-03-31, 100 + i
        "per-row": make_days("per-row", start="2025-01-11", cost=100.0, violated=()),
        "box": make_days("box", n=121, start="2024-12-01", cost=200.0, violated=()),
    }
    t = comparison_table(runs).set_index("label")
    assert list(t.columns) == [c for c in COMPARISON_COLUMNS if c != "label"] + [
        "held_soc", "held_voltage"]
    assert list(t.index) == ["rolling", "per-row", "box"]
    # common dates: 2025-01-11 .. 2025-03-31 = rolling's days 10..89
    assert (t["days"] == 80).all()
    assert t.loc["rolling", "held"] == 72  # 10, 20, ..., 80 violated
    assert t.loc["rolling", "share_violated"] == pytest.approx(8 / 80)
    assert (t.loc["rolling", "ci_low"], t.loc["rolling", "ci_high"]) == pytest.approx(
        _wilson_by_hand(72, 80))
    assert t.loc["per-row", "share_violated"] == 0.0
    cost = sum(100 + i for i in range(10, 90))
    assert t.loc["rolling", "cost"] == pytest.approx(cost)
    assert t.loc["per-row", "cost"] == pytest.approx(8000.0)
    assert t.loc["box", "cost"] == pytest.approx(16000.0)
    assert t.loc["rolling", "premium_vs_per_row_pct"] == pytest.approx((cost / 8000 - 1) * 100)
    assert t.loc["per-row", "premium_vs_per_row_pct"] == 0.0
    assert t.loc["box", "premium_vs_per_row_pct"] == pytest.approx(100.0)
    assert t.loc["rolling", "premium_share_of_box"] == pytest.approx((cost - 8000) / 8000)
    assert t.loc["per-row", "premium_share_of_box"] == 0.0
    assert t.loc["box", "premium_share_of_box"] == 1.0
    # 80 common days: windows of 60 from position 60 do not fit
    assert t["max_rolling_60_violated"].isna().all()
    assert t.loc["rolling", "time_s"] == pytest.approx(120.0)
    assert t.loc["rolling", "curtailment_mwh"] == pytest.approx(40.0)


def test_comparison_nan_handling() -> None:
    days = make_days(n=130, soft=(3, 4, 125))
    t = comparison_table({"rolling": days}).iloc[0]
    assert t["days"] == 130
    assert t["soft_days"] == 3
    assert math.isnan(t["premium_vs_per_row_pct"])
    assert math.isnan(t["premium_share_of_box"])
    assert t["max_rolling_60_violated"] == pytest.approx(rolling_violation_share(days))
    # a box no dearer than the per-row run: no share of its premium
    same = {"per-row": make_days("per-row", cost=100.0), "box": make_days("box", cost=100.0),
            "x": make_days()}
    flat = comparison_table(same).set_index("label")
    assert flat["premium_share_of_box"].isna().all()
    assert flat.loc["x", "premium_vs_per_row_pct"] == pytest.approx(
        (sum(100 + i for i in range(90)) / 9000 - 1) * 100)
    assert comparison_table(same, per_row=None)["premium_vs_per_row_pct"].isna().all()
    # no common date: zero days, NaN shares
    apart = comparison_table({"a": make_days(n=5), "b": make_days(n=5, start="2026-01-01")})
    assert list(apart["days"]) == [0, 0]
    assert apart["share_violated"].isna().all()
    assert comparison_table({}).empty
    assert list(comparison_table({}).columns) == list(COMPARISON_COLUMNS)
    # a family only one run has
    extra = make_days(n=5).assign(held_substation=[True, True, False, True, True])
    fam = comparison_table({"a": extra, "b": make_days(n=5)}).set_index("label")
    assert fam.loc["a", "held_substation"] == 4
    assert math.isnan(fam.loc["b", "held_substation"])


# --- figures ------------------------------------------------------------------------------

def _renders(fig: Any) -> None:
    fig.savefig(io.BytesIO(), format="png")


def _legend(ax: Any) -> Any:
    legend = ax.get_legend()
    assert legend is not None
    return legend


def _data(line: Any, axis: str = "y") -> list[Any]:
    return list(np.asarray(line.get_ydata() if axis == "y" else line.get_xdata()))


def test_monthly_reliability_figure() -> None:
    from matplotlib.figure import Figure

    runs = {"rolling": make_days(), "per-row": make_days("per-row", violated=())}
    fig = plot_monthly_reliability(runs, beta=0.9)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert len(ax.get_lines()) == 3  # one per run and the beta line
    assert len(ax.collections) == 2  # one Wilson band per run
    beta_line = ax.get_lines()[-1]
    assert beta_line.get_linestyle() == "--"
    assert _data(beta_line) == [0.9, 0.9]
    # each month with the days it stands on
    assert [t.get_text() for t in ax.get_xticklabels()] == ["Jan\nn=31", "Feb\nn=28",
                                                            "Mar\nn=31"]
    assert _data(ax.get_lines()[0]) == pytest.approx([27 / 31, 26 / 28, 28 / 31])
    labels = [t.get_text() for t in _legend(ax).get_texts()]
    assert labels == ["rolling", "per-row",
                      "beta = 0.9 (a long-run target, not a monthly promise)"]
    _renders(fig)


def test_calendar_figure() -> None:
    from matplotlib.colors import to_rgba

    days = make_days(soft=(5, 40, 50))  # 40 and 50 are also violated
    fig = plot_calendar(days)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    legend = _legend(ax)
    patches = legend.get_patches()
    assert len(patches) == 3
    assert [to_rgba(p.get_facecolor()) for p in patches] == [
        to_rgba(COLOURS[k]) for k in ("held", "violated", "soft")]
    assert len(legend.get_lines()) == 1  # the x on soft-and-violated days
    mesh = ax.collections[0]
    values = mesh.get_array()
    assert isinstance(values, np.ma.MaskedArray)
    shown = values.compressed()
    # 2025-01-01 is a Wednesday: 90 days span 14 weeks; 8 cells blank
    assert values.size == 7 * 14
    assert shown.size == 90
    assert int((shown == 2).sum()) == 3
    assert int((shown == 1).sum()) == 9 - 2
    assert int((shown == 0).sum()) == 90 - 9 - 1
    assert ax.get_title() == "rolling: 81 of 90 days held, 9 violated, 3 soft"
    _renders(fig)
    plain = plot_calendar(make_days(n=20, violated=()))
    assert len(_legend(plain.axes[0]).get_patches()) == 3
    assert len(_legend(plain.axes[0]).get_lines()) == 0


def test_knob_figure() -> None:
    fig = plot_knob(make_days())
    ax = fig.axes[0]
    lines = ax.get_lines()
    assert len(lines) == 3  # theta, held days, violated days
    assert len(_data(lines[1], "x")) == 81
    assert len(_data(lines[2], "x")) == 9
    assert ax.get_ylabel() == "theta"
    _renders(fig)
    no_knob = plot_knob(make_days(theta=False, violated=()))
    ax = no_knob.axes[0]
    assert len(ax.get_lines()) == 2  # no violated day, no marker line for them
    assert "epsilon" in ax.get_ylabel()
    assert "theta is NaN" in _legend(ax).get_texts()[0].get_text()
    assert _data(ax.get_lines()[0]) == [0.02] * 90
    _renders(no_knob)


def test_daily_cost_figure() -> None:
    runs = {"rolling": make_days(), "box": make_days("box", n=60, cost=200.0)}
    fig = plot_daily_cost(runs)
    ax = fig.axes[0]
    assert [len(_data(line, "x")) for line in ax.get_lines()] == [90, 60]
    assert [t.get_text() for t in _legend(ax).get_texts()] == ["rolling", "box"]
    assert ax.get_ylabel() == "realised cost ($)"
    _renders(fig)


def test_mcnemar_pairs_the_days() -> None:
    """13 days violated by one plan only, 3 by the other only, 16 by both: the exact
    binomial test of 3 in 16 (two-sided), whatever the days both violate."""
    from wdrmpc.backtest._tables import mcnemar_p

    dates = [str(d.date()) for d in pd.date_range("2025-01-01", periods=100)]
    a = pd.DataFrame({"date": dates, "held": [True] * 100})
    b = pd.DataFrame({"date": dates, "held": [True] * 100})
    a.loc[:2, "held"] = False  # 3 days a only
    b.loc[3:15, "held"] = False  # 13 days b only
    a.loc[20:35, "held"] = False  # 16 days both
    b.loc[20:35, "held"] = False
    assert mcnemar_p(a, b) == pytest.approx(0.021270751953125, rel=1e-12)
    assert mcnemar_p(a, a) == 1.0
    t = comparison_table({"rolling": make_days(), "per-row": make_days("per-row")})
    assert math.isnan(t.loc[t.label == "per-row", "mcnemar_p_vs_per_row"].iloc[0])
    assert t.loc[t.label == "rolling", "mcnemar_p_vs_per_row"].iloc[0] == 1.0  # same days
