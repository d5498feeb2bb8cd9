"""Year-long series by calendar date, for a rolling backtest: :class:`DatedHistory`.

Every series of a scenario is laid out one row per calendar day, ``(D, per_day)``, slot
``k`` of a day starting ``k * dt_h`` hours after midnight (local standard time). The PV
history fixes the dates; demand and price are given for the same dates:

* PV, built-in: the 365 days of the TMY file (``data.pv_weather``) through the chain of
  :mod:`wdrmpc.data._pv`, dated ``year-01-01 .. year-12-31`` by day of year (a TMY is a
  typical year stitched from months of different years, so the date only places a day in
  its season). A file (``data.pv_csv``, columns ``timestamp, pv_pu``): every day of the
  file, whole and consecutive.
* Demand, built-in: demandlib's BDEW 2025 profiles H25 (household, dynamised) + G25
  (commerce), 1 GWh a year each, for the calendar of each date (workday, Saturday,
  Sunday, with the US federal holidays as Sundays: the built-in weather is a US TMY),
  15 min averaged to hourly means. A file (``timestamp, demand``) must cover every PV
  date. Either is normalised by its largest value over the history (peak 1.0).
* Price, built-in: the synthetic day of :mod:`wdrmpc.data._price` on every date (no
  seasons). A file (``timestamp, price_per_mwh``) must cover every PV date.
"""

from __future__ import annotations

import calendar
import datetime as _dt
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.data._io import _read_table, read_series
from wdrmpc.data._price import builtin_price_day
from wdrmpc.data._pv import _yearly_pu, tmy_path
from wdrmpc.data._scenario import _get, _is_builtin, feeder_load_shape
from wdrmpc.data._time import check_builtin_resolution, slots_per_day
from wdrmpc.errors import DataError, shown

if TYPE_CHECKING:
    import pandas as pd

    from wdrmpc.config import ScenarioConfig

__all__ = ["DatedHistory", "dated_history"]

#: dates a message lists before it gives only the count
_SHOWN = 10


@dataclass(frozen=True, eq=False)
class DatedHistory:
    """Every dated series of a scenario, one row per calendar day.

    Attributes
    ----------
    dates : numpy.ndarray
        ``(D,)`` ``datetime64[D]``, consecutive days, increasing.
    dt_h : float
        Slot length, h.
    pv_pu : numpy.ndarray
        ``(D, per_day)`` PV output per unit of rating, the same for every unit; or
        ``(D, per_day, P)`` the distinct per-unit profiles of the units (SimBench), each
        unit's column in :attr:`pv_profile_index`. Slot ``k`` of a day starts at
        ``k * dt_h`` h (local standard time).
    demand : numpy.ndarray
        ``(D, per_day)`` demand multiplier of the case loads (built-in: the year's peak
        hour 1.0; a user's dated file: as given, since a normalisation by its peak would
        read the days to come); or ``(D, per_day, n)`` one multiplier of each node's nominal load
        (SimBench's relative profiles, not normalised).
    price_per_mwh : numpy.ndarray
        ``(D, per_day)`` charging price, $/MWh.
    sources : Mapping of str to str
        Keys ``"pv"``, ``"demand"``, ``"price"``: one sentence each naming the data set
        and where it comes from.
    pv_profile_index : numpy.ndarray or None
        ``(R,)`` int, each PV unit's column of a three-dimensional :attr:`pv_pu`; None
        with one profile for all units.

    The arrays are read-only copies of the ones passed in.
    """

    dates: np.ndarray
    dt_h: float
    pv_pu: np.ndarray
    demand: np.ndarray
    price_per_mwh: np.ndarray
    sources: Mapping[str, str]
    pv_profile_index: np.ndarray | None = None

    def __post_init__(self) -> None:
        per_day = slots_per_day(float(self.dt_h))
        dates = np.asarray(self.dates)
        if dates.ndim != 1 or dates.size == 0 or dates.dtype != np.dtype("datetime64[D]"):
            raise DataError(f"DatedHistory.dates must be a non-empty (D,) datetime64[D] "
                            f"array; got shape {dates.shape}, dtype {dates.dtype}")
        steps = np.diff(dates).astype(np.int64)
        if np.any(steps != 1):
            k = int(np.flatnonzero(steps != 1)[0])
            raise DataError(f"DatedHistory.dates must be consecutive increasing days; "
                            f"{dates[k]} is followed by {dates[k + 1]}")
        fields: dict[str, Any] = {"dates": dates.copy(), "dt_h": float(self.dt_h)}
        for name in ("pv_pu", "demand", "price_per_mwh"):
            arr = np.array(getattr(self, name), dtype=float)
            wide = name != "price_per_mwh" and arr.ndim == 3
            if arr.shape[:2] != (dates.size, per_day) or (arr.ndim != 2 and not wide):
                raise DataError(f"DatedHistory.{name} has shape {arr.shape}, expected "
                                f"({dates.size}, {per_day}): one row per date, "
                                f"24 / dt_h = {per_day} slots a day")
            if not np.all(np.isfinite(arr)):
                raise DataError(f"DatedHistory.{name} holds a non-finite value")
            fields[name] = arr
        missing = [k for k in ("pv", "demand", "price") if k not in self.sources]
        if missing:
            raise DataError(f"DatedHistory.sources lacks the key(s) {missing}; give one "
                            "sentence each for 'pv', 'demand' and 'price'")
        fields["sources"] = MappingProxyType({str(k): str(v) for k, v in self.sources.items()})
        index = self.pv_profile_index
        if (index is None) != (fields["pv_pu"].ndim == 2):
            raise DataError("DatedHistory.pv_profile_index is needed with (and only with) "
                            "one PV profile per unit, a (D, per_day, P) pv_pu")
        if index is not None:
            index = np.array(index, dtype=np.int64)
            if index.ndim != 1 or index.size == 0 or index.min() < 0 \
                    or index.max() >= fields["pv_pu"].shape[2]:
                raise DataError(f"DatedHistory.pv_profile_index {index.tolist()} must name "
                                f"columns 0 .. {fields['pv_pu'].shape[2] - 1} of pv_pu")
            fields["pv_profile_index"] = index
        for name, value in fields.items():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n_days(self) -> int:
        """``D``, the number of days."""
        return int(self.dates.shape[0])

    @property
    def per_day(self) -> int:
        """Slots a day, ``24 / dt_h``."""
        return int(self.pv_pu.shape[1])

    def day(self, date: str | np.datetime64 | _dt.date) -> int:
        """Index of a date in the history.

        Parameters
        ----------
        date : str, numpy.datetime64 or datetime.date
            An ISO date ``"YYYY-MM-DD"``, or a date (a ``datetime`` counts by its date).

        Returns
        -------
        int
            ``i`` with ``dates[i] == date``.

        Raises
        ------
        DataError
            A string that is not an ISO date, or a date outside the history (the message
            names the history's first and last date).
        """
        d = _as_date(date)
        i = int((d - self.dates[0]).astype(np.int64))
        if not 0 <= i < self.n_days:
            raise DataError(f"date {d} is not in the history, which runs from "
                            f"{self.dates[0]} to {self.dates[-1]}; choose a date in that "
                            "range")
        return i

    def window(self, day: int, n: int) -> np.ndarray:
        """The ``n`` days before day ``day``: indices ``day - n .. day - 1``.

        Parameters
        ----------
        day : int
            Index of the day to be predicted (the training window ends the day before).
        n : int
            Days in the window, >= 1.

        Returns
        -------
        numpy.ndarray
            ``(n,)`` int64, increasing.

        Raises
        ------
        DataError
            ``n < 1``, ``day`` not in the history, or a window that starts before the
            history (the message names the first day a window of ``n`` days allows).
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise DataError(f"a training window of {shown(n)} days holds no day; use a "
                            "whole number of days >= 1 (--window)")
        n = int(n)
        if isinstance(day, int | np.integer) and not isinstance(day, bool) \
                and 0 <= day and n >= self.n_days:  # no day of the history has n before it
            raise DataError(
                f"a training window of {n} days before "
                f"{self.dates[0] + np.timedelta64(int(day), 'D')} needs {n} days of history; "
                f"the history has only {self.n_days} days ({self.dates[0]} .. "
                f"{self.dates[-1]}): shorten the window to at most {self.n_days - 1} days "
                "(--window), or give a longer history")
        i = self._index(day)
        if i - n < 0:
            raise DataError(
                f"a training window of {n} days before {self.dates[i]} needs history from "
                f"{self.dates[i] - np.timedelta64(n, 'D')}; the history starts "
                f"{self.dates[0]}: start the span on {self.dates[0] + np.timedelta64(n, 'D')} "
                "or later, or shorten the window (--window)")
        return np.arange(i - n, i, dtype=np.int64)

    def label(self, day: int) -> str:
        """ISO date of day ``day``, ``"YYYY-MM-DD"``."""
        return str(self.dates[self._index(day)])

    def _index(self, day: int) -> int:
        """``day`` as an index of the history, or DataError."""
        if isinstance(day, bool) or not isinstance(day, int | np.integer):
            raise DataError(f"day = {shown(day)} must be a whole day index; use "
                            "DatedHistory.day('YYYY-MM-DD') to find a date's index")
        if not 0 <= int(day) < self.n_days:
            raise DataError(f"day {int(day)} is not in the history's days 0 .. "
                            f"{self.n_days - 1} ({self.dates[0]} .. {self.dates[-1]})")
        return int(day)


def _as_date(date: object) -> np.datetime64:
    """``date`` as ``datetime64[D]``; DataError for anything that is not a date."""
    if isinstance(date, str):
        try:
            return np.datetime64(_dt.date.fromisoformat(date.strip()), "D")
        except ValueError:
            raise DataError(f"cannot read the date {date!r}; give an ISO date such as "
                            "'2025-01-10' (YYYY-MM-DD)") from None
    if isinstance(date, _dt.datetime):
        return np.datetime64(date.date(), "D")
    if isinstance(date, _dt.date):
        return np.datetime64(date, "D")
    if isinstance(date, np.datetime64) and not np.isnat(date):
        unit = np.datetime_data(date.dtype)[0]
        if unit not in ("Y", "M", "W", "generic"):
            return date.astype("datetime64[D]")
    raise DataError(f"cannot read the date {shown(date)}; give an ISO date string "
                    "'YYYY-MM-DD', a datetime.date or a numpy.datetime64 of a day")


def _listed(items: list[str]) -> str:
    """The first :data:`_SHOWN` items, and how many there are."""
    text = ", ".join(items[:_SHOWN])
    if len(items) > _SHOWN:
        return f"{text}, ... (first {_SHOWN} of {len(items)})"
    return f"{text} ({len(items)} in all)" if len(items) > 1 else text


# ---------------------------------------------------------------- dated files


def _local_index(ts: Any) -> pd.DatetimeIndex:
    """Timestamps as a naive index of local wall-clock times (a UTC offset dropped)."""
    import pandas as pd

    idx = pd.DatetimeIndex(ts)
    return idx.tz_localize(None) if idx.tz is not None else idx


def _day_rows(path: Path, idx: pd.DatetimeIndex, dt_h: float) -> tuple[np.ndarray, np.ndarray]:
    """Dates of the rows and the rows each holds, ``(dates, counts)``; DataError if a
    timestamp is not the start of a slot of its day."""
    day = idx.to_numpy().astype("datetime64[D]")
    offset_s = (idx.to_numpy() - day).astype("timedelta64[s]").astype(np.int64)
    step_s = max(1, round(dt_h * 3600))
    off = np.flatnonzero(offset_s % step_s != 0)
    if off.size:
        t = idx[int(off[0])]
        raise DataError(f"{path}: timestamp {t} is {offset_s[off[0]] / 60:g} min after "
                        f"midnight, not the start of a slot (slot k of a day starts at "
                        f"k * time.dt_h = k * {dt_h:g} h); give each slot's start time")
    dates, counts = np.unique(day, return_counts=True)
    return dates, counts


def _prescan(path: Path, dt_h: float) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`_day_rows` of a file read before :func:`read_series`, so that missing and
    partial days are listed rather than the first gap; None if the timestamps cannot be
    read or are not increasing (then :func:`read_series` names the fault)."""
    import pandas as pd

    df = _read_table(path)
    if "timestamp" not in df.columns or len(df) == 0:
        return None
    try:
        ts = pd.to_datetime(df["timestamp"], errors="coerce")
        if ts.isna().any():
            return None
        idx = _local_index(ts)
    except (TypeError, ValueError, AttributeError):
        return None
    if not idx.is_monotonic_increasing or idx.has_duplicates:
        return None
    return _day_rows(path, idx, dt_h)


def _rows_text(dates: np.ndarray, counts: np.ndarray) -> list[str]:
    """``"2025-01-03"`` for a missing date, ``"2025-01-03 (12 rows)"`` for a partial one."""
    return [str(d) if c == 0 else f"{d} ({c} rows)"
            for d, c in zip(dates, counts, strict=True)]


def _check_whole_days(path: Path, dates: np.ndarray, counts: np.ndarray,
                      dt_h: float, per_day: int) -> np.ndarray:
    """Every date from the first to the last must have ``per_day`` rows (a PV file)."""
    span = np.arange(dates[0], dates[-1] + np.timedelta64(1, "D"))
    partial = dates[counts != per_day]
    missing = np.setdiff1d(span, dates)
    problems = []
    if partial.size:
        txt = _rows_text(partial, counts[counts != per_day])
        problems.append(f"{partial.size} day(s) are not whole (a day at time.dt_h = "
                        f"{dt_h:g} h has {per_day} rows): {_listed(txt)}")
    if missing.size:
        problems.append(f"{missing.size} date(s) between the first day {dates[0]} and the "
                        f"last {dates[-1]} have no rows: {_listed([str(d) for d in missing])}")
    if problems:
        raise DataError(f"{path}: a dated PV file needs every day whole and consecutive; "
                        + "; and ".join(problems) + "; "
                        + " and ".join(fix for fix, bad in (
                            ("complete or drop the partial days", partial.size),
                            ("fill in the missing dates", missing.size)) if bad))
    return span


def _check_covers(path: Path, what: str, dates: np.ndarray, counts: np.ndarray,
                  need: np.ndarray, dt_h: float, per_day: int) -> None:
    """Every date of ``need`` must have ``per_day`` rows (a demand or price file)."""
    pos = np.searchsorted(dates, need)
    pos_ok = np.minimum(pos, dates.size - 1)
    have = np.where(dates[pos_ok] == need, counts[pos_ok], 0)
    bad = have != per_day
    if np.any(bad):
        txt = _rows_text(need[bad], have[bad])
        raise DataError(
            f"{path}: {what} must cover every date of the PV history ({need[0]} .. "
            f"{need[-1]}) with {per_day} rows a day (time.dt_h = {dt_h:g} h); "
            f"{int(bad.sum())} date(s) are missing or partial: {_listed(txt)}; extend the "
            f"file to those dates, or use {what} = 'builtin'"
        )


def _read_dated(path: str | Path, column: str, kind: str, dt_h: float, what: str,
                need: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Column ``column`` of a dated file as ``(dates, (D, per_day) values)``: the file's
    own dates (``need`` None, a PV file) or the dates ``need`` (a demand or price file)."""
    p = Path(path)
    per_day = slots_per_day(dt_h)

    def check(dates: np.ndarray, counts: np.ndarray) -> None:
        if need is None:
            _check_whole_days(p, dates, counts, dt_h, per_day)
        else:
            _check_covers(p, what, dates, counts, need, dt_h, per_day)

    scanned = _prescan(p, dt_h)
    if scanned is not None:  # missing and partial days listed, not only the first gap
        check(*scanned)
    df = read_series(p, columns=[column], kind=kind, dt_h=dt_h)
    idx = _local_index(df.index)
    dates, counts = _day_rows(p, idx, dt_h)
    check(dates, counts)
    values = df[column].to_numpy(dtype=float)
    if need is None:
        return dates, values.reshape(dates.size, per_day)
    keep = np.isin(idx.to_numpy().astype("datetime64[D]"), need)
    return need, values[keep].reshape(need.size, per_day)


# ---------------------------------------------------------------- built-in demand


@functools.lru_cache(maxsize=8)
def _bdew_year(year: int) -> np.ndarray:
    """H25 + G25 for 1 GWh a year each, hourly means in kW, ``(days of year, 24)``, with
    the US federal holidays of ``year`` as Sundays; read-only."""
    import pandas as pd
    from demandlib.bdew import G25, H25
    from pandas.tseries.holiday import USFederalHolidayCalendar

    n_days = 366 if calendar.isleap(year) else 365
    idx = pd.date_range(f"{year}-01-01", periods=n_days * 96, freq="15min")
    holidays = list(USFederalHolidayCalendar().holidays(start=f"{year}-01-01",
                                                        end=f"{year}-12-31").date)
    kw = (np.asarray(H25(idx, holidays=holidays), dtype=float)
          + np.asarray(G25(idx, holidays=holidays), dtype=float))
    if kw.shape != (n_days * 96,) or not np.all(np.isfinite(kw)):
        raise DataError(f"demandlib's BDEW profiles for {year} have {kw.size} finite "
                        f"quarter hours, expected {n_days * 96}; check the demandlib "
                        "installation (demandlib >= 0.2)")
    hourly = kw.reshape(n_days, 24, 4).mean(axis=2)
    hourly.setflags(write=False)
    return hourly


def _builtin_demand(dates: np.ndarray) -> np.ndarray:
    """:func:`_bdew_year` rows of ``dates`` (any years), unnormalised."""
    years = dates.astype("datetime64[Y]").astype(np.int64) + 1970
    rows = []
    for y in np.unique(years):
        sel = dates[years == y]
        doy = (sel - np.datetime64(f"{int(y):04d}-01-01", "D")).astype(np.int64)
        rows.append(_bdew_year(int(y))[doy])
    return np.concatenate(rows, axis=0)


def _span(dates: np.ndarray) -> str:
    return f"{dates[0]} .. {dates[-1]}"


def _peak_normalised(values: np.ndarray, what: str) -> np.ndarray:
    peak = float(values.max())
    if not peak > 0:
        raise DataError(f"{what} has no positive value over the PV history's dates; cannot "
                        "normalise its peak to 1")
    return values / peak


# ---------------------------------------------------------------- the history


def dated_history(config: ScenarioConfig, *, year: int | None = None) -> DatedHistory:
    """Every series of a scenario by calendar date, for a rolling backtest.

    Parameters
    ----------
    config : ScenarioConfig
        Reads ``time.dt_h``, ``case`` and ``data.{pv_weather, pv_csv, demand, price,
        profile_source}`` (``data.pv_months`` is not used: every day is kept).
    year : int, optional
        Year the built-in PV's 365 TMY days are dated in (default 2025); not a leap year.
        Ignored with ``data.pv_csv`` (the file's dates are used). SimBench profiles are
        2016's (another year is refused).

    Returns
    -------
    DatedHistory

    Raises
    ------
    DataError
        SimBench profiles; ``dt_h`` that does not divide 24 h, or built-in data at
        ``dt_h != 1``; a leap ``year`` with the built-in PV; ``data.demand = "feeder"``;
        a PV file with partial or missing days; a demand or price file that misses a
        date of the PV history (the dates are listed).
    """
    if str(_get(config, "data.profile_source", "builtin")) == "simbench":
        return _simbench_history(config, year)
    year = 2025 if year is None else year
    dt_h = float(_get(config, "time.dt_h", 1.0))
    per_day = slots_per_day(dt_h)

    pv_csv = _get(config, "data.pv_csv")
    if _is_builtin(pv_csv):
        dates, pv, pv_src = _builtin_pv(config, year, dt_h)
    else:
        dates, pv = _read_dated(pv_csv, "pv_pu", "pv", dt_h, "data.pv_csv")
        pv_src = (f"User file {pv_csv} (column pv_pu, per unit of the array rating), "
                  f"every day as dated in the file, {_span(dates)}.")

    demand_src = _get(config, "data.demand", "builtin")
    if _is_builtin(demand_src):
        check_builtin_resolution(dt_h, "demand")
        demand = _peak_normalised(_builtin_demand(dates), "the built-in demand")
        years = sorted({str(d)[:4] for d in (dates[0], dates[-1])})
        dem_src = (
            "BDEW 2025 standard load profiles H25 (household, dynamised) + G25 "
            "(commerce), 1 GWh a year each, from demandlib, on the calendar of each date "
            f"with the US federal holidays of {'-'.join(years)} (pandas' "
            "USFederalHolidayCalendar) as Sundays, because the built-in weather is a US "
            "TMY; 15 min averaged to hourly means, normalised by the history's peak hour.")
    elif str(demand_src) == "feeder":
        demand, dem_src = _feeder_days(config, dates, dt_h)
    else:
        _, raw = _read_dated(demand_src, "demand", "demand", dt_h, "data.demand",
                             need=dates)
        if np.any(raw < 0):
            raise DataError(f"data.demand = {str(demand_src)!r}: a demand multiplier is "
                            "negative; the column holds multipliers of the case loads")
        # as given: normalising by the history's peak would read the days to come
        demand = raw
        dem_src = (f"User file {demand_src} (column demand), on the PV history's dates "
                   f"{_span(dates)}, taken as given: multipliers of the case loads.")

    price_src = _get(config, "data.price", "builtin")
    if _is_builtin(price_src):
        check_builtin_resolution(dt_h, "price")
        price = np.tile(builtin_price_day(), (dates.size, 1))
        pr_src = ("The built-in synthetic Nordic summer day-ahead day "
                  "(wdrmpc.data._price) repeated on every date; it has no seasons or "
                  "weekdays: give a dated file (data.price) for real prices.")
    else:
        _, price = _read_dated(price_src, "price_per_mwh", "price", dt_h, "data.price",
                               need=dates)
        pr_src = (f"User file {price_src} (column price_per_mwh, $/MWh), on the PV "
                  f"history's dates {_span(dates)}.")

    assert pv.shape == demand.shape == price.shape == (dates.size, per_day)
    return DatedHistory(dates=dates, dt_h=dt_h, pv_pu=pv, demand=demand,
                        price_per_mwh=price,
                        sources={"pv": pv_src, "demand": dem_src, "price": pr_src})


def _builtin_pv(config: ScenarioConfig, year: int,
                dt_h: float) -> tuple[np.ndarray, np.ndarray, str]:
    """Dates, ``(365, 24)`` per-unit PV and the source sentence of the built-in TMY."""
    if isinstance(year, bool) or not isinstance(year, int | np.integer) \
            or not 1 <= int(year) <= 9998:
        raise DataError(f"year = {shown(year)} must be a calendar year such as 2025")
    year = int(year)
    weather = str(_get(config, "data.pv_weather", "723170TYA.CSV"))
    if calendar.isleap(year):
        raise DataError(
            f"year = {year} is a leap year, but the built-in PV weather {weather!r} is a "
            "typical meteorological year of 365 days; name a non-leap year (e.g. "
            f"{year + 1}) or give a dated "
            "PV file (data.pv_csv)")
    check_builtin_resolution(dt_h, "PV")
    pu, _ = _yearly_pu(str(tmy_path(weather)))
    dates = np.arange(np.datetime64(f"{year:04d}-01-01", "D"),
                      np.datetime64(f"{year + 1:04d}-01-01", "D"))
    src = (f"NREL typical meteorological year {weather} (shipped with pvlib) through "
           "the PVWatts-style chain of wdrmpc.data._pv; a TMY is a typical year stitched "
           f"from months of different years, its 365 days dated {year}-01-01 .. "
           f"{year}-12-31 by day of year.")
    return dates, np.array(pu, dtype=float), src


def _simbench_history(config: ScenarioConfig, year: int | None) -> DatedHistory:
    """SimBench's own 2016 by date: per-node demand, per-profile PV; the built-in price
    (by hour, held over the hour's slots) or a dated price file."""
    from wdrmpc.data._simbench import SIMBENCH_YEAR, simbench_days

    if year is not None and int(year) != SIMBENCH_YEAR:
        raise DataError(f"year = {year}: SimBench profiles are {SIMBENCH_YEAR}'s; leave the "
                        "year unset (--year) for a SimBench scenario")
    dates, pv, index, demand = simbench_days(config)
    dt_h = float(_get(config, "time.dt_h", 1.0))
    per_day = slots_per_day(dt_h)
    price_src = _get(config, "data.price", "builtin")
    if _is_builtin(price_src):
        hours = (np.arange(per_day) * dt_h).astype(np.int64) % 24
        price = np.tile(builtin_price_day()[hours], (dates.size, 1))
        pr_src = ("The built-in synthetic Nordic summer day-ahead day (wdrmpc.data._price), "
                  "each hour's price held over its slots, on every date; no seasons.")
    else:
        _, price = _read_dated(price_src, "price_per_mwh", "price", dt_h, "data.price",
                               need=dates)
        pr_src = f"User file {price_src} (column price_per_mwh, $/MWh), {_span(dates)}."
    code = str(_get(config, "case", ""))
    return DatedHistory(
        dates=dates, dt_h=dt_h, pv_pu=pv, demand=demand, price_per_mwh=price,
        pv_profile_index=index,
        sources={"pv": f"SimBench {code}: the relative renewable profiles of {SIMBENCH_YEAR} "
                       "of the PV generators at each unit's bus (capacity-weighted), slot "
                       "means of the 15-min rows.",
                 "demand": f"SimBench {code}: the relative load profiles of {SIMBENCH_YEAR} "
                           "per node, per unit of its nominal load.",
                 "price": pr_src})


def _feeder_days(config: ScenarioConfig, dates: np.ndarray, dt_h: float
                 ) -> tuple[np.ndarray, str]:
    """``data.demand = "feeder"``: the three-phase feeder's own daily load shape
    (:func:`~wdrmpc.data._scenario.feeder_load_shape`) on every date, normalised by its
    peak; it has no seasons."""
    case = str(_get(config, "case", ""))
    day = _peak_normalised(feeder_load_shape(config, dt_h)[None, :], "the feeder's load shape")
    return (np.tile(day, (dates.size, 1)),
            f"The daily load shape of feeder {case!r} (its OpenDSS LoadShape) on every "
            "date, normalised by its peak; it has no seasons, weekdays or holidays: give a "
            "dated file (data.demand) for those.")
