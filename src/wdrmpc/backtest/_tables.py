"""Tables of a rolling backtest (a year of operation, one row per day) as pandas DataFrames.

A run is a frame ``days`` with one row per operated day: ``date`` (ISO ``"2025-02-01"``),
``month``, ``label``, ``beta``, ``held`` (the realised day had no violation of any counted
family), ``held_<family>`` for each constraint family present, ``realised_cost`` ($),
``violation_hours``, ``curtailment_mwh``, ``soft_periods`` and ``time_s`` (with the other
per-day columns the backtest writes, which these tables do not read). Families are read
from the ``held_<family>`` column names, never from a fixed list.

Every share of held days comes with its Wilson score 95 % interval; every premium is a
ratio of costs summed over the SAME dates of both runs (an inner join on ``date``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pandas as pd

from wdrmpc.errors import DataError, shown

__all__ = ["MONTHLY_COLUMNS", "COMPARISON_COLUMNS", "comparison_table", "families",
           "mcnemar_p", "monthly_table", "rolling_violation_share", "wilson_interval"]

#: z of a two-sided 95 % normal interval (the 0.975 quantile of the standard normal)
Z95 = 1.959963984540054

#: the columns of :func:`monthly_table`, before its ``held_<family>`` counts
MONTHLY_COLUMNS = ("month", "days", "held", "share_held", "ci_low", "ci_high", "beta", "cost",
                   "premium_vs_per_row_pct", "premium_vs_box_pct", "curtailment_mwh",
                   "violation_hours", "soft_days")

#: the columns of :func:`comparison_table`, before its ``held_<family>`` counts
COMPARISON_COLUMNS = ("label", "days", "held", "share_violated", "ci_low", "ci_high", "beta",
                      "cost", "premium_vs_per_row_pct", "premium_share_of_box",
                      "max_rolling_60_violated", "soft_days", "curtailment_mwh", "time_s",
                      "mcnemar_p_vs_per_row")

_TABLE_NEEDS = ("date", "month", "beta", "held", "realised_cost", "violation_hours",
                "curtailment_mwh", "soft_periods")
_COST_NEEDS = ("date", "realised_cost")


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``k / n``.

    Parameters
    ----------
    k : int
        Successes, ``0 <= k <= n``.
    n : int
        Trials; ``n = 0`` gives the uninformative ``(0.0, 1.0)``.
    z : float, optional
        The normal quantile of the two-sided level (default: 95 %).

    Returns
    -------
    tuple of float
        ``(low, high)`` with ``p = k / n``::

            centre = (p + z**2 / (2 n)) / (1 + z**2 / n)
            half   = z / (1 + z**2 / n) * sqrt(p (1 - p) / n + z**2 / (4 n**2))

        and ``low = centre - half``, ``high = centre + half``. At ``k = 0`` the formula
        gives ``low = 0`` and at ``k = n`` ``high = 1`` exactly; those edges are returned
        as exact 0.0 and 1.0 (not a rounding error away), and both ends are clipped to
        ``[0, 1]``.

    Raises
    ------
    DataError
        ``n < 0``, ``k`` outside ``[0, n]`` or ``z`` not positive and finite.
    """
    if n < 0 or k < 0 or k > n:
        raise DataError(f"wilson_interval needs 0 <= k <= n, got k = {shown(k)}, "
                        f"n = {shown(n)}")
    if not (math.isfinite(z) and z > 0):
        raise DataError(f"wilson_interval needs a positive finite z, got {shown(z)}")
    if n == 0:
        return 0.0, 1.0
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def families(days: pd.DataFrame) -> list[str]:
    """The constraint families of a run: the ``<family>`` of each ``held_<family>`` column,
    in column order."""
    return [str(c)[len("held_"):] for c in days.columns
            if str(c).startswith("held_") and len(str(c)) > len("held_")]


def _check(days: pd.DataFrame, needs: Iterable[str], what: str) -> pd.DataFrame:
    """``days`` sorted by date, with a ``_day`` datetime key; its columns and dates checked."""
    if not isinstance(days, pd.DataFrame):
        raise DataError(f"{what}: expected a pandas DataFrame of days, got "
                        f"{type(days).__name__}")
    missing = [c for c in needs if c not in days.columns]
    if missing:
        raise DataError(f"{what}: the day frame has no column(s) {', '.join(missing)} "
                        f"(it has {', '.join(map(str, days.columns))})")
    try:
        key = pd.to_datetime(days["date"], format="ISO8601")
    except (ValueError, TypeError) as exc:
        raise DataError(f"{what}: column 'date' holds a value that is not an ISO date "
                        f"(\"2025-02-01\"): {exc}") from exc
    if key.isna().any():
        raise DataError(f"{what}: column 'date' has {int(key.isna().sum())} missing value(s)")
    dup = key[key.duplicated()]
    if len(dup):
        raise DataError(f"{what}: one row per day expected, but date(s) "
                        f"{', '.join(d.strftime('%Y-%m-%d') for d in dup.unique()[:5])} "
                        "repeat")
    for col in ("held", *(f"held_{f}" for f in families(days))):
        if col in days.columns and days[col].isna().any():
            raise DataError(f"{what}: column {col!r} has {int(days[col].isna().sum())} "
                            "missing value(s); a day either held or did not")
    out = days.assign(_day=key.to_numpy())
    return out.sort_values("_day", kind="stable").reset_index(drop=True)


def _sum(values: pd.Series) -> float:
    """Sum skipping NaN; NaN when every value is NaN (or there are none)."""
    return float(values.sum(min_count=1))


def _first(values: pd.Series) -> float:
    """The first non-NaN value (a run's beta is one number), NaN if none."""
    v = pd.to_numeric(values, errors="coerce").dropna()
    return float(v.iloc[0]) if len(v) else math.nan


def _ref_costs(ref: pd.DataFrame | None, what: str) -> pd.Series | None:
    """A reference run's realised cost indexed by day (None: no reference)."""
    if ref is None:
        return None
    r = _check(ref, _COST_NEEDS, what)
    return pd.Series(r["realised_cost"].to_numpy(dtype=float), index=r["_day"])


def _premium_pct(days: pd.DataFrame, ref: pd.Series | None) -> float:
    """``(cost / reference cost on the same dates - 1) * 100``; dates where either cost is
    NaN are left out; NaN with no reference, no common date or a zero reference cost."""
    if ref is None:
        return math.nan
    own = pd.Series(days["realised_cost"].to_numpy(dtype=float), index=days["_day"])
    both = pd.concat([own, ref], axis=1, join="inner").dropna()
    if both.empty:
        return math.nan
    base = float(both.iloc[:, 1].sum())
    if base == 0.0:
        return math.nan
    return (float(both.iloc[:, 0].sum()) / base - 1.0) * 100.0


def _held_counts(days: pd.DataFrame, fams: Iterable[str]) -> dict[str, Any]:
    return {f"held_{f}": int(days[f"held_{f}"].astype(bool).sum())
            if f"held_{f}" in days.columns else math.nan for f in fams}


def monthly_table(days: pd.DataFrame, *, per_row: pd.DataFrame | None = None,
                  box: pd.DataFrame | None = None) -> pd.DataFrame:
    """Reliability, cost and premiums of one run, month by month and over the year.

    Parameters
    ----------
    days : DataFrame
        One row per day of one run (columns ``date``, ``month``, ``beta``, ``held``,
        ``realised_cost``, ``violation_hours``, ``curtailment_mwh``, ``soft_periods`` and
        any ``held_<family>``).
    per_row, box : DataFrame, optional
        The day frames of the reference runs (the per-row and the box formulation); only
        their ``date`` and ``realised_cost`` are read.

    Returns
    -------
    DataFrame
        One row per month present, in the calendar order of the days (the order in which
        each month first appears in date order: a span from July to June starts at 7),
        then a ``"year"`` row over all days. Columns :data:`MONTHLY_COLUMNS`:

        - ``month``: the ``month`` value (int), ``"year"`` on the last row
        - ``days``: days in the row; ``held``: those held; ``share_held`` = held / days
          (NaN with no days)
        - ``ci_low``, ``ci_high``: the Wilson 95 % interval of ``share_held``
        - ``beta``: the run's beta (its first non-NaN value)
        - ``cost``: the sum of ``realised_cost`` (NaN costs skipped; NaN if all are)
        - ``premium_vs_per_row_pct``, ``premium_vs_box_pct``: ``(cost / reference cost -
          1) * 100`` with both costs summed over the dates the row and the reference
          share (inner join on ``date``, dates where either cost is NaN left out); NaN
          with no reference, no common date or a zero reference cost
        - ``curtailment_mwh``, ``violation_hours``: sums (NaN skipped); ``soft_days``:
          days with ``soft_periods > 0``

        A month present in two years (a span of more than eleven months, say February to
        February) is one row over both.

        then ``held_<family>``: the days each family (:func:`families`) held.

    Raises
    ------
    DataError
        A column is missing, a date is not ISO or repeats, or ``held`` has a missing value.
    """
    d = _check(days, _TABLE_NEEDS, "monthly_table")
    refs = (_ref_costs(per_row, "monthly_table (per_row)"),
            _ref_costs(box, "monthly_table (box)"))
    fams = families(d)
    beta = _first(d["beta"])

    def row(month: Any, g: pd.DataFrame) -> dict[str, Any]:
        n = len(g)
        k = int(g["held"].astype(bool).sum())
        lo, hi = wilson_interval(k, n)
        return {
            "month": month,
            "days": n,
            "held": k,
            "share_held": k / n if n else math.nan,
            "ci_low": lo,
            "ci_high": hi,
            "beta": beta,
            "cost": _sum(g["realised_cost"]),
            "premium_vs_per_row_pct": _premium_pct(g, refs[0]),
            "premium_vs_box_pct": _premium_pct(g, refs[1]),
            "curtailment_mwh": float(g["curtailment_mwh"].sum()),
            "violation_hours": int(g["violation_hours"].sum()),
            "soft_days": int((g["soft_periods"] > 0).sum()),
            **_held_counts(g, fams),
        }

    months = pd.unique(d["month"])
    rows = [row(int(m), d[d["month"] == m]) for m in months]
    rows.append(row("year", d))
    return pd.DataFrame(rows, columns=[*MONTHLY_COLUMNS, *(f"held_{f}" for f in fams)])


def rolling_violation_share(days: pd.DataFrame, window: int = 60, skip: int = 60) -> float:
    """The largest share of violated days over any ``window`` consecutive days.

    Parameters
    ----------
    days : DataFrame
        One row per day of one run (columns ``date`` and ``held``).
    window : int, optional
        The window length in rows (>= 1).
    skip : int, optional
        The first window position counted (>= 0): the first ``skip`` days are a warm-up
        (a rolling estimator with too little history yet).

    Returns
    -------
    float
        With the rows sorted by date and numbered from 0, and ``v[i] = 1`` where row ``i``
        did not hold (0 where it held): the maximum over every start position
        ``s >= skip`` with ``s + window <= len(days)`` of ``mean(v[s : s + window])``.
        Windows are of consecutive ROWS in date order (a missing calendar day does not
        break a window). NaN when no such window exists (fewer than
        ``skip + window`` days).

    Raises
    ------
    DataError
        ``window < 1`` or ``skip < 0``, or the day frame is malformed.
    """
    if int(window) != window or window < 1:
        raise DataError(f"rolling_violation_share: window must be an integer >= 1, got "
                        f"{shown(window)}")
    if int(skip) != skip or skip < 0:
        raise DataError(f"rolling_violation_share: skip must be an integer >= 0, got "
                        f"{shown(skip)}")
    d = _check(days, ("date", "held"), "rolling_violation_share")
    v = (~d["held"].astype(bool)).to_numpy(dtype=float)
    if skip + window > v.size:
        return math.nan
    sums = np.convolve(v[skip:], np.ones(int(window)), mode="valid")
    return float(sums.max() / window)


def comparison_table(runs: Mapping[str, pd.DataFrame], *, per_row: str | None = "per-row",
                     box: str | None = "box") -> pd.DataFrame:
    """The runs side by side on the dates they ALL share.

    Parameters
    ----------
    runs : Mapping of str to DataFrame
        The day frame of each run, by its label (the key names the row, not the frame's
        ``label`` column). Columns as :func:`monthly_table`, plus ``time_s``.
    per_row, box : str or None, optional
        The labels of the per-row and the box reference runs among ``runs`` (None: none).

    Returns
    -------
    DataFrame
        One row per run, in the order of ``runs``, every number over the dates every run
        has (an inner join on ``date``; a run's other days are left out). Columns
        :data:`COMPARISON_COLUMNS`:

        - ``label``: the run's key; ``days``: the number of common dates
        - ``held``: common days held; ``share_violated`` = 1 - held / days (NaN with no
          common date)
        - ``ci_low``, ``ci_high``: the Wilson 95 % interval of the share HELD
        - ``beta``: the run's beta (its first non-NaN value)
        - ``cost``: the sum of ``realised_cost`` (NaN costs skipped; NaN if all are)
        - ``premium_vs_per_row_pct``: ``(cost / per-row cost - 1) * 100``; NaN without a
          per-row run or with a zero per-row cost
        - ``premium_share_of_box``: ``(cost - per-row cost) / (box cost - per-row cost)``,
          the share of the box premium this run pays (0 for the per-row run, 1 for the
          box); NaN without either reference or with a zero box premium
        - ``mcnemar_p_vs_per_row``: :func:`mcnemar_p` against the per-row run, paired
          on the common dates (NaN for the per-row run itself, or without one);
        - ``max_rolling_60_violated``: :func:`rolling_violation_share` (60-day windows
          from day 60) over the common days
        - ``soft_days``: days with ``soft_periods > 0``; ``curtailment_mwh``, ``time_s``:
          sums (NaN skipped)

        then ``held_<family>`` for every family of any run (NaN for a run without it).

    Raises
    ------
    DataError
        A run's frame is malformed (see :func:`monthly_table`), or lacks ``time_s``.
    """
    checked = {str(label): _check(d, (*_TABLE_NEEDS, "time_s"), f"comparison_table ({label})")
               for label, d in runs.items()}
    fams: list[str] = []
    for d in checked.values():
        fams.extend(f for f in families(d) if f not in fams)
    columns = [*COMPARISON_COLUMNS, *(f"held_{f}" for f in fams)]
    if not checked:
        return pd.DataFrame(columns=columns)
    common = None
    for d in checked.values():
        dates = pd.Index(d["_day"])
        common = dates if common is None else common.intersection(dates)
    assert common is not None
    shared = {label: d[d["_day"].isin(common)].reset_index(drop=True)
              for label, d in checked.items()}
    costs = {label: _sum(d["realised_cost"]) for label, d in shared.items()}
    base = costs.get(per_row) if per_row is not None else None
    top = costs.get(box) if box is not None else None
    rows = []
    for label, d in shared.items():
        n = len(d)
        k = int(d["held"].astype(bool).sum())
        lo, hi = wilson_interval(k, n)
        cost = costs[label]
        premium = (cost / base - 1.0) * 100.0 if base else math.nan
        span = top - base if base is not None and top is not None else math.nan
        rows.append({
            "label": label,
            "days": n,
            "held": k,
            "share_violated": 1.0 - k / n if n else math.nan,
            "ci_low": lo,
            "ci_high": hi,
            "beta": _first(d["beta"]),
            "cost": cost,
            "premium_vs_per_row_pct": premium,
            "premium_share_of_box": (cost - base) / span
            if base is not None and span and math.isfinite(span) else math.nan,
            "max_rolling_60_violated": rolling_violation_share(d, 60, 60),
            "soft_days": int((d["soft_periods"] > 0).sum()),
            "curtailment_mwh": float(d["curtailment_mwh"].sum()),
            "time_s": float(d["time_s"].sum()),
            "mcnemar_p_vs_per_row": (mcnemar_p(d, shared[per_row])
                                     if per_row in shared and label != per_row else math.nan),
            **_held_counts(d, fams),
        })
    return pd.DataFrame(rows, columns=columns)


def mcnemar_p(a: pd.DataFrame, b: pd.DataFrame) -> float:
    """Exact two-sided McNemar p-value of "plans ``a`` and ``b`` violate as often", paired
    on the dates both have: the binomial test of the days violated by one plan only
    (1.0 when they never disagree). Days are taken as independent, as the intervals are."""
    from scipy.stats import binomtest

    m = a[["date", "held"]].merge(b[["date", "held"]], on="date", suffixes=("_a", "_b"))
    ha, hb = m["held_a"].astype(bool), m["held_b"].astype(bool)
    only_a, only_b = int((~ha & hb).sum()), int((ha & ~hb).sum())
    if only_a + only_b == 0:
        return 1.0
    return float(binomtest(min(only_a, only_b), only_a + only_b, 0.5).pvalue)
