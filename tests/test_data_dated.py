"""Year-long data by calendar date (``wdrmpc.data.dated_history``) for a rolling backtest."""

from __future__ import annotations

import dataclasses
import datetime as dt
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from wdrmpc.config import ScenarioConfig, load_config
from wdrmpc.data import DatedHistory, builtin_price_day, dated_history
from wdrmpc.errors import DataError


def _cfg(dt_h: float = 1.0, **data: Any) -> ScenarioConfig:
    cfg = load_config("paper-38bus")
    return dataclasses.replace(cfg, time=dataclasses.replace(cfg.time, dt_h=dt_h),
                               data=dataclasses.replace(cfg.data, **data))


def _write(path: Path, column: str, start: str, periods: int, dt_h: float = 1.0,
           values: np.ndarray | None = None, drop: tuple[str, ...] = ()) -> Path:
    """A dated CSV of ``periods`` slots from ``start``; rows on the dates ``drop`` left out."""
    ts = pd.date_range(start, periods=periods, freq=pd.Timedelta(hours=dt_h))
    vals = np.linspace(0.1, 0.9, periods) if values is None else values
    df = pd.DataFrame({"timestamp": ts.strftime("%Y-%m-%d %H:%M:%S"), column: vals})
    df = df[~ts.normalize().isin(pd.to_datetime(list(drop)))]
    df.to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def hist() -> DatedHistory:
    return dated_history(load_config("paper-38bus"))


def _month(h: DatedHistory) -> np.ndarray:
    return h.dates.astype("datetime64[M]").astype(np.int64) % 12 + 1


def _bdew_day(date: str, holidays: list[dt.date] | None) -> np.ndarray:
    """demandlib's H25 + G25 of one date, hourly means (kW for 1 GWh a year each)."""
    from demandlib.bdew import G25, H25

    idx = pd.date_range(date, periods=96, freq="15min")
    kw = np.asarray(H25(idx, holidays=holidays)) + np.asarray(G25(idx, holidays=holidays))
    return kw.reshape(24, 4).mean(axis=1)


# ------------------------------------------------------------------ built-in history


def test_builtin_history_is_a_dated_year(hist: DatedHistory) -> None:
    assert hist.n_days == 365
    assert hist.dates.dtype == np.dtype("datetime64[D]")
    assert str(hist.dates[0]) == "2025-01-01"
    assert str(hist.dates[-1]) == "2025-12-31"
    assert np.all(np.diff(hist.dates).astype(np.int64) == 1)
    assert hist.dt_h == 1.0
    for arr in (hist.pv_pu, hist.demand, hist.price_per_mwh):
        assert arr.shape == (365, 24)
        assert not arr.flags.writeable
    assert set(hist.sources) == {"pv", "demand", "price"}
    assert "typical" in hist.sources["pv"]
    assert "2025-01-01" in hist.sources["pv"]
    assert "US federal holidays" in hist.sources["demand"]
    assert "no seasons" in hist.sources["price"]


def test_builtin_pv_has_seasons(hist: DatedHistory) -> None:
    assert hist.pv_pu.min() >= 0.0
    assert hist.pv_pu.max() <= 1.0
    energy = hist.pv_pu.sum(axis=1)  # per-unit hours a day
    month = _month(hist)
    assert energy[month == 1].mean() < energy[month == 7].mean()
    assert energy[month == 12].mean() < energy[month == 6].mean()
    assert np.all(hist.pv_pu[:, :4] == 0.0)  # no sun before 04:00 LST in Greensboro


def test_builtin_demand_peak_and_weekdays(hist: DatedHistory) -> None:
    assert hist.demand.max() == 1.0
    assert hist.demand.min() > 0.0
    sat, wed = hist.demand[hist.day("2025-07-05")], hist.demand[hist.day("2025-07-02")]
    assert not np.allclose(sat, wed, rtol=1e-3)
    assert hist.demand[_month(hist) == 7].max() < 1.0  # seasons: a summer day peaks lower


def test_us_federal_holiday_has_the_holiday_profile(hist: DatedHistory) -> None:
    pytest.importorskip("demandlib")
    i = hist.day("2025-07-04")  # Independence Day, a Friday
    assert dt.date(2025, 7, 4).weekday() == 4
    want = _bdew_day("2025-07-04", [dt.date(2025, 7, 4)])
    ratio = hist.demand[i] / want  # the year's peak, the same factor every hour
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
    plain = _bdew_day("2025-07-04", None)  # as a working Friday
    assert not np.allclose(hist.demand[i] / hist.demand[i].max(), plain / plain.max(),
                           rtol=1e-3)
    friday = hist.demand[hist.day("2025-06-27")]
    assert not np.allclose(hist.demand[i], friday, rtol=1e-3)


def test_builtin_price_repeats_the_day(hist: DatedHistory) -> None:
    np.testing.assert_array_equal(hist.price_per_mwh, np.tile(builtin_price_day(), (365, 1)))


def test_builtin_is_cached() -> None:
    from wdrmpc.data._dated import _bdew_year

    dated_history(load_config("paper-38bus"))
    before = _bdew_year.cache_info().hits
    dated_history(load_config("paper-38bus"))
    assert _bdew_year.cache_info().hits > before


def test_leap_year_is_refused() -> None:
    with pytest.raises(DataError, match="2024 is a leap year") as err:
        dated_history(load_config("paper-38bus"), year=2024)
    assert "365 days" in str(err.value)
    assert "non-leap year (e.g. 2025)" in str(err.value)


def test_other_year_dates_the_same_days() -> None:
    h = dated_history(load_config("paper-38bus"), year=2023)
    assert h.label(0) == "2023-01-01"
    assert h.label(364) == "2023-12-31"


def test_feeder_demand_needs_a_feeder() -> None:
    with pytest.raises(DataError, match="three-phase OpenDSS feeder.*'case38si'"):
        dated_history(_cfg(demand="feeder"))


def test_feeder_demand_repeats_its_load_shape() -> None:
    pytest.importorskip("opendssdirect")
    from wdrmpc.network import daily_load_shape

    h = dated_history(load_config("ieee123"))
    shape = np.asarray(daily_load_shape("ieee123"), dtype=float)[:24]
    np.testing.assert_allclose(h.demand[0], shape / shape.max())
    np.testing.assert_array_equal(h.demand[0], h.demand[200])
    assert "no seasons" in h.sources["demand"]


def test_simbench_year_by_date() -> None:
    """SimBench's own 2016: per-node demand and per-profile PV, each day its own rows,
    equal to the single-day reader's on that day."""
    pytest.importorskip("simbench")
    from wdrmpc.data import expand_pv_units
    from wdrmpc.data._simbench import simbench_demand_multiplier, simbench_year

    cfg = expand_pv_units(load_config("simbench-mv-rural"))
    h = dated_history(cfg)
    assert (h.n_days, h.label(0), h.label(365)) == (366, "2016-01-01", "2016-12-31")
    assert h.pv_pu.ndim == 3
    assert h.pv_profile_index is not None
    assert h.pv_profile_index.size == len(cfg.pv)
    year = simbench_year(str(cfg.case))
    d = h.day("2016-06-01")
    single = simbench_demand_multiplier(year, day=d, n_slots=24, dt_h=1.0, start_hour=0.0)
    np.testing.assert_allclose(h.demand[d], single, rtol=1e-12, atol=1e-12)
    summer, winter = h.pv_pu[h.day("2016-06-21")].sum(), h.pv_pu[h.day("2016-12-21")].sum()
    assert summer > 2 * winter
    with pytest.raises(DataError, match="2016's"):
        dated_history(cfg, year=2025)


def test_resolution_checks() -> None:
    with pytest.raises(DataError, match="does not divide a day"):
        dated_history(_cfg(dt_h=0.7))
    with pytest.raises(DataError, match="built-in PV profile is hourly"):
        dated_history(_cfg(dt_h=0.5))


# ------------------------------------------------------------------ day, window, label


def test_day_accepts_dates(hist: DatedHistory) -> None:
    assert hist.day("2025-01-01") == 0
    assert hist.day("2025-07-04") == 184
    assert hist.day(np.datetime64("2025-12-31")) == 364
    assert hist.day(dt.date(2025, 2, 1)) == 31
    assert hist.day(dt.datetime(2025, 2, 1, 13, 30)) == 31
    assert hist.label(184) == "2025-07-04"


@pytest.mark.parametrize("date", ["2026-01-01", "2024-12-31"])
def test_day_outside_history_names_the_range(hist: DatedHistory, date: str) -> None:
    with pytest.raises(DataError) as err:
        hist.day(date)
    msg = str(err.value)
    assert date in msg
    assert "2025-01-01" in msg
    assert "2025-12-31" in msg


@pytest.mark.parametrize("date", ["2025-13-01", "tomorrow", "2025-02-30"])
def test_bad_date_string(hist: DatedHistory, date: str) -> None:
    with pytest.raises(DataError, match="YYYY-MM-DD") as err:
        hist.day(date)
    assert repr(date) in str(err.value)


def test_window_indices(hist: DatedHistory) -> None:
    w = hist.window(hist.day("2025-01-31"), 30)
    assert w.dtype == np.int64
    np.testing.assert_array_equal(w, np.arange(30))
    np.testing.assert_array_equal(hist.window(100, 1), [99])


def test_window_before_history_names_the_fix(hist: DatedHistory) -> None:
    with pytest.raises(DataError) as err:
        hist.window(hist.day("2025-01-10"), 30)
    assert str(err.value) == (
        "a training window of 30 days before 2025-01-10 needs history from 2024-12-11; the "
        "history starts 2025-01-01: start the span on 2025-01-31 or later, or shorten the "
        "window (--window)")


def test_window_errors(hist: DatedHistory) -> None:
    with pytest.raises(DataError, match="window of 0 days.*>= 1 .*--window"):
        hist.window(10, 0)
    with pytest.raises(DataError, match=r"only 365 days \(2025-01-01 .. 2025-12-31\).*at most 364"):
        hist.window(10, 400)
    with pytest.raises(DataError, match="window of 365 days before 2026-01-01.*only 365 days"):
        hist.window(365, 365)  # a span past the history is still a too-long window
    with pytest.raises(DataError, match="window of 'a' days"):
        hist.window(10, "a")  # type: ignore[arg-type]
    with pytest.raises(DataError, match="day 365 is not in.*2025-01-01 .. 2025-12-31"):
        hist.window(365, 3)
    with pytest.raises(DataError, match="day 400 is not in"):
        hist.label(400)


def test_history_checks_its_fields() -> None:
    dates = np.array(["2025-01-01", "2025-01-03"], dtype="datetime64[D]")
    rows = np.zeros((2, 24))
    src = {"pv": "a", "demand": "b", "price": "c"}
    with pytest.raises(DataError, match="consecutive.*2025-01-01 is followed by 2025-01-03"):
        DatedHistory(dates=dates, dt_h=1.0, pv_pu=rows, demand=rows, price_per_mwh=rows,
                     sources=src)
    with pytest.raises(DataError, match=r"pv_pu has shape \(2, 24\), expected \(1, 24\)"):
        DatedHistory(dates=dates[:1], dt_h=1.0, pv_pu=rows, demand=rows[:1],
                     price_per_mwh=rows[:1], sources=src)


# ------------------------------------------------------------------ user files


def test_user_files_keep_their_dates(tmp_path: Path) -> None:
    dt_h, per_day = 0.5, 48
    pv = _write(tmp_path / "pv.csv", "pv_pu", "2024-02-28", 3 * per_day, dt_h)  # leap day
    dem_vals = np.arange(1.0, 6 * per_day + 1)
    dem_vals[-1] = 1e6  # after the PV dates: not read
    dem = _write(tmp_path / "d.csv", "demand", "2024-02-27", 6 * per_day, dt_h, dem_vals)
    price = _write(tmp_path / "p.csv", "price_per_mwh", "2024-02-28", 3 * per_day, dt_h,
                   np.linspace(20.0, 80.0, 3 * per_day))
    h = dated_history(_cfg(dt_h=dt_h, pv_csv=str(pv), demand=str(dem), price=str(price)),
                      year=2024)
    assert [h.label(i) for i in range(h.n_days)] == ["2024-02-28", "2024-02-29", "2024-03-01"]
    assert h.dt_h == dt_h
    assert h.pv_pu.shape == (3, per_day)
    np.testing.assert_allclose(h.pv_pu.ravel(), np.linspace(0.1, 0.9, 3 * per_day))
    # as given: a normalisation by the history's peak would read days to come
    np.testing.assert_array_equal(h.demand.ravel(), dem_vals[per_day:4 * per_day])
    np.testing.assert_allclose(h.price_per_mwh.ravel(), np.linspace(20.0, 80.0, 3 * per_day))
    assert str(pv) in h.sources["pv"]
    assert "2024-02-28 .. 2024-03-01" in h.sources["pv"]
    assert str(dem) in h.sources["demand"]
    assert str(price) in h.sources["price"]


def test_user_pv_with_builtin_demand(tmp_path: Path, hist: DatedHistory) -> None:
    pv = _write(tmp_path / "pv.csv", "pv_pu", "2025-07-01", 7 * 24)
    h = dated_history(_cfg(pv_csv=str(pv)))
    assert h.label(0) == "2025-07-01"
    assert h.n_days == 7
    assert h.demand.max() == 1.0  # the history's peak hour, here a July one
    ref = hist.demand[hist.day("2025-07-01"):hist.day("2025-07-08")]
    np.testing.assert_allclose(h.demand, ref / ref.max(), rtol=1e-12)
    np.testing.assert_array_equal(h.price_per_mwh, np.tile(builtin_price_day(), (7, 1)))


def test_user_pv_missing_dates_are_listed(tmp_path: Path) -> None:
    pv = _write(tmp_path / "pv.csv", "pv_pu", "2025-03-01", 10 * 24,
                drop=("2025-03-04", "2025-03-05"))
    with pytest.raises(DataError) as err:
        dated_history(_cfg(pv_csv=str(pv)))
    msg = str(err.value)
    assert str(pv) in msg
    assert "2 date(s)" in msg
    assert "2025-03-04, 2025-03-05 (2 in all)" in msg
    assert msg.endswith("fill in the missing dates")


def test_user_pv_partial_day_is_named(tmp_path: Path) -> None:
    pv = _write(tmp_path / "pv.csv", "pv_pu", "2025-03-01 05:00", 3 * 24)
    with pytest.raises(DataError) as err:
        dated_history(_cfg(pv_csv=str(pv)))
    msg = str(err.value)
    assert "2025-03-01 (19 rows)" in msg
    assert "2025-03-04 (5 rows)" in msg
    assert "24 rows" in msg
    assert "complete or drop the partial days" in msg


def test_many_missing_dates_show_the_first_ten(tmp_path: Path) -> None:
    pv = _write(tmp_path / "pv.csv", "pv_pu", "2025-01-01", 40 * 24,
                drop=tuple(f"2025-01-{d:02d}" for d in range(3, 28)))
    with pytest.raises(DataError, match=r"2025-01-03, .*2025-01-12, \.\.\. \(first 10 of 25\)"):
        dated_history(_cfg(pv_csv=str(pv)))


def test_user_pv_off_slot_timestamps(tmp_path: Path) -> None:
    pv = _write(tmp_path / "pv.csv", "pv_pu", "2025-03-01 00:30", 2 * 24)
    with pytest.raises(DataError, match="00:30:00 is 30 min after midnight.*slot"):
        dated_history(_cfg(pv_csv=str(pv)))


@pytest.mark.parametrize(("field", "column"), [("demand", "demand"),
                                               ("price", "price_per_mwh")])
def test_dated_file_must_cover_the_pv_dates(tmp_path: Path, field: str, column: str) -> None:
    pv = _write(tmp_path / "pv.csv", "pv_pu", "2025-03-01", 5 * 24)
    other = _write(tmp_path / f"{field}.csv", column, "2025-03-01", 4 * 24,
                   values=np.linspace(30.0, 60.0, 4 * 24), drop=("2025-03-03",))
    data: dict[str, Any] = {"pv_csv": str(pv), field: str(other)}
    with pytest.raises(DataError) as err:
        dated_history(_cfg(**data))
    msg = str(err.value)
    assert f"data.{field} must cover every date of the PV history" in msg
    assert "2025-03-01 .. 2025-03-05" in msg
    assert "2025-03-03, 2025-03-05 (2 in all)" in msg


def test_dated_file_partial_pv_date(tmp_path: Path) -> None:
    pv = _write(tmp_path / "pv.csv", "pv_pu", "2025-03-01", 2 * 24)
    dem = _write(tmp_path / "d.csv", "demand", "2025-03-01 06:00", 2 * 24)
    with pytest.raises(DataError, match=r"2025-03-01 \(18 rows\)"):
        dated_history(_cfg(pv_csv=str(pv), demand=str(dem)))
