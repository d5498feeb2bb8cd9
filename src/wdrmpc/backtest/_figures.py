"""Figures of a rolling backtest (matplotlib ``Figure`` objects, no pyplot state).

Each function takes the day frames of :mod:`wdrmpc.backtest._tables` (one row per day of
one run) and returns a constrained-layout :class:`matplotlib.figure.Figure`; none calls
``pyplot`` or shows anything. Held days are green, violated days red and days on which
the plan needed soft constraints (``soft_periods > 0``) orange throughout; legends sit
beside the axes, not over the data.
"""

from __future__ import annotations

import calendar
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from wdrmpc.backtest._tables import _check, monthly_table
from wdrmpc.errors import DataError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["COLOURS", "plot_calendar", "plot_daily_cost", "plot_knob",
           "plot_monthly_reliability"]

#: the colour of a held, a violated and a soft day (``soft_periods > 0``)
COLOURS = {"held": "tab:green", "violated": "tab:red", "soft": "tab:orange"}

_LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 7,
           "borderaxespad": 0.0}
_WEEKDAYS = ("Mon", "Tue", "Wed", "Thu", "Fri", "Sat", "Sun")


def _figure(width: float, height: float) -> tuple[Figure, Any]:
    """A constrained-layout figure with one axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    return fig, fig.add_subplot()


def _date_axis(ax: Any) -> None:
    """Concise date ticks on the x axis."""
    from matplotlib.dates import AutoDateLocator, ConciseDateFormatter

    locator = AutoDateLocator()
    ax.xaxis.set_major_locator(locator)
    ax.xaxis.set_major_formatter(ConciseDateFormatter(locator))
    ax.set_xlabel("date")


def _label(days: pd.DataFrame, default: str = "run") -> str:
    """The run's name: its first ``label`` value, ``default`` without one."""
    if "label" in days.columns and len(days) and pd.notna(days["label"].iloc[0]):
        return str(days["label"].iloc[0])
    return default


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**_LEGEND)


def plot_monthly_reliability(runs: Mapping[str, pd.DataFrame], beta: float) -> Figure:
    """The share of held days per month of each run, with its Wilson 95 % band.

    Parameters
    ----------
    runs : Mapping of str to DataFrame
        The day frames by run label (the key is the legend entry).
    beta : float
        The reliability target, drawn as a dashed horizontal line.

    Returns
    -------
    Figure
        One axes: per run a line of :func:`monthly_table`'s ``share_held`` with its
        ``ci_low``..``ci_high`` band (``fill_between``), then the beta line. The x axis
        holds every month of any run, by name, in the calendar order of their days (a
        span from July to June starts at July).
    """
    tables = {str(label): monthly_table(days).iloc[:-1] for label, days in runs.items()}
    firsts: dict[int, pd.Timestamp] = {}
    for label, days in runs.items():
        d = _check(days, ("date", "month"), f"plot_monthly_reliability ({label})")
        for m, first in d.groupby("month", sort=False)["_day"].min().items():
            firsts[int(m)] = min(first, firsts.get(int(m), first))
    order = sorted(firsts, key=lambda m: firsts[m])
    pos = {m: i for i, m in enumerate(order)}
    fig, ax = _figure(max(6.0, 0.55 * len(order) + 3.0), 3.4)
    for label, t in tables.items():
        x = np.array([pos[int(m)] for m in t["month"]], dtype=float)
        line = ax.plot(x, t["share_held"].to_numpy(dtype=float), "o-", ms=3, label=label)[0]
        ax.fill_between(x, t["ci_low"].to_numpy(dtype=float),
                        t["ci_high"].to_numpy(dtype=float), color=line.get_color(),
                        alpha=0.2, lw=0)
    ax.axhline(beta, color="k", ls="--", lw=1,
               label=f"beta = {beta:g} (a long-run target, not a monthly promise)")
    counts: dict[int, int] = {}
    for t in tables.values():
        for m, n in zip(t["month"], t["days"], strict=True):
            counts[int(m)] = max(counts.get(int(m), 0), int(n))
    ax.set_xticks(range(len(order)),
                  [f"{calendar.month_abbr[m]}\nn={counts.get(m, 0)}" for m in order])
    ax.set_xlabel("month (n: days)")
    ax.set_ylabel("share of days held")
    ax.set_ylim(top=1.02)
    ax.set_title("days held per month (band: Wilson 95 %, as if the days were independent)",
                 fontsize=10)
    _legend(ax)
    return fig


def plot_calendar(days: pd.DataFrame) -> Figure:
    """A calendar of the run's span, each day coloured by how it went.

    Parameters
    ----------
    days : DataFrame
        One row per day of one run (``date``, ``held``, ``soft_periods``).

    Returns
    -------
    Figure
        One axes: weeks (Monday first) as columns and weekdays as rows, from the week of
        the first date to that of the last. A day with ``soft_periods > 0`` is orange
        (the count matches the tables' ``soft_days``), an other held day green and an
        other violated one red; a soft day that was also violated carries a black
        ``x``. Days outside the span, or inside it without a row, stay blank. The
        legend holds one patch per colour (held, violated, soft) and the ``x`` marker
        when one is drawn; the x ticks mark the first day of each month.
    """
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    d = _check(days, ("date", "held", "soft_periods"), "plot_calendar")
    label = _label(d)
    if d.empty:
        fig, ax = _figure(6.0, 2.6)
        ax.set_title(f"{label}: no days", fontsize=10)
        ax.set_axis_off()
        return fig
    day = pd.DatetimeIndex(d["_day"]).normalize()
    monday = day[0] - pd.Timedelta(days=int(day[0].weekday()))
    offset = np.asarray((day - monday).days)
    col, row = offset // 7, np.asarray(day.weekday)
    n_weeks = int(col.max()) + 1
    held = d["held"].astype(bool).to_numpy()
    soft = (d["soft_periods"] > 0).to_numpy()
    code = np.where(soft, 2, np.where(held, 0, 1))
    grid = np.ma.masked_all((7, n_weeks))
    grid[row, col] = code
    cmap = ListedColormap([COLOURS["held"], COLOURS["violated"], COLOURS["soft"]])
    norm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5], cmap.N)
    fig, ax = _figure(max(6.0, 0.2 * n_weeks + 3.0), 2.8)
    ax.pcolormesh(np.arange(n_weeks + 1), np.arange(8), grid, cmap=cmap, norm=norm,
                  edgecolors="white", linewidth=0.5)
    handles: list[Any] = [Patch(facecolor=COLOURS[k], label=k if k != "soft" else
                                "soft (soft periods > 0)")
                          for k in ("held", "violated", "soft")]
    both = soft & ~held
    if both.any():
        handles.append(ax.plot(col[both] + 0.5, row[both] + 0.5, "kx", ms=4, ls="none",
                               label="soft and violated")[0])
    ax.set_xlim(0, n_weeks)
    ax.set_ylim(7, 0)
    ax.set_aspect("equal")
    ax.set_yticks(np.arange(7) + 0.5, _WEEKDAYS, fontsize=7)
    starts = pd.date_range(day[0], day[-1], freq="MS")
    if day[0].day != 1:
        starts = starts.insert(0, day[0])
    ticks = [((s - monday).days // 7 + 0.5) for s in starts]
    names = [calendar.month_abbr[s.month] + (f"\n{s.year}" if i == 0 or s.month == 1 else "")
             for i, s in enumerate(starts)]
    ax.set_xticks(ticks, names, fontsize=7)
    ax.tick_params(length=0)
    n, k = len(d), int(held.sum())
    ax.set_title(f"{label}: {k} of {n} days held, {n - k} violated, {int(soft.sum())} soft",
                 fontsize=10)
    ax.legend(handles=handles, **_LEGEND)
    return fig


def plot_knob(days: pd.DataFrame) -> Figure:
    """The online knob theta over the days, with the held and violated days marked.

    Parameters
    ----------
    days : DataFrame
        One row per day of one run (``date``, ``held``, ``theta``, ``epsilon_used``).

    Returns
    -------
    Figure
        One axes: ``theta`` as a step (each day's value held through the day), a green
        dot on each held day and a red ``x`` on each violated day, at that day's value
        (a marker line only where such days exist). When ``theta`` is NaN on every day
        (the run has no online knob), ``epsilon_used`` is drawn instead, and its legend
        entry and y label say so.
    """
    d = _check(days, ("date", "held", "theta", "epsilon_used"), "plot_knob")
    theta = pd.to_numeric(d["theta"], errors="coerce").to_numpy(dtype=float)
    if np.isfinite(theta).any():
        y, name, ylabel = theta, "theta (online knob)", "theta"
    else:
        y = pd.to_numeric(d["epsilon_used"], errors="coerce").to_numpy(dtype=float)
        name = "epsilon_used (no online knob: theta is NaN)"
        ylabel = "epsilon used (theta is NaN)"
    x = d["_day"].to_numpy()
    held = d["held"].astype(bool).to_numpy()
    fig, ax = _figure(9.0, 3.2)
    ax.step(x, y, where="post", color="k", lw=1, label=name)
    if held.any():
        ax.plot(x[held], y[held], "o", color=COLOURS["held"], ms=2, ls="none",
                label=f"held day ({int(held.sum())})")
    if (~held).any():
        ax.plot(x[~held], y[~held], "x", color=COLOURS["violated"], ms=5, ls="none",
                label=f"violated day ({int((~held).sum())})")
    _date_axis(ax)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{_label(d)}: {name.split(' (')[0]} per day", fontsize=10)
    _legend(ax)
    return fig


def plot_daily_cost(runs: Mapping[str, pd.DataFrame]) -> Figure:
    """The realised cost of each day, one line per run.

    Parameters
    ----------
    runs : Mapping of str to DataFrame
        The day frames (``date``, ``realised_cost``) by run label (the legend entry).

    Returns
    -------
    Figure
        One axes with one line per run over its dates (in date order).
    """
    fig, ax = _figure(9.0, 3.2)
    for label, days in runs.items():
        d = _check(days, ("date", "realised_cost"), f"plot_daily_cost ({label})")
        try:
            cost = d["realised_cost"].to_numpy(dtype=float)
        except (TypeError, ValueError) as exc:
            raise DataError(f"plot_daily_cost ({label}): column 'realised_cost' is not "
                            f"numeric: {exc}") from exc
        ax.plot(d["_day"].to_numpy(), cost, lw=1, label=str(label))
    _date_axis(ax)
    ax.set_ylabel("realised cost ($)")
    ax.set_title("realised cost per day", fontsize=10)
    _legend(ax)
    return fig
