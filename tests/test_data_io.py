"""Tests of the validated reader and of user-supplied series."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from wdrmpc.data import build_scenario_data, read_series
from wdrmpc.errors import DataError


def _frame(n: int = 24, col: str = "pv_pu", start: str = "2021-06-01") -> pd.DataFrame:
    ts = pd.date_range(start, periods=n, freq="h")
    return pd.DataFrame({"timestamp": ts, col: np.linspace(0.0, 0.5, n)})


@pytest.fixture(params=["csv", "parquet"])
def fmt(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def _write(df: pd.DataFrame, tmp_path: Path, fmt: str) -> Path:
    p = tmp_path / f"s.{fmt}"
    if fmt == "csv":
        df.to_csv(p, index=False)
    else:
        df.to_parquet(p)
    return p


def test_reads_valid(tmp_path: Path, fmt: str) -> None:
    p = _write(_frame(), tmp_path, fmt)
    out = read_series(p, columns=["pv_pu"], kind="pv")
    assert len(out) == 24
    assert out.index.name == "time"


def test_gap_names_row_and_timestamp(tmp_path: Path, fmt: str) -> None:
    df = _frame().drop(index=5).reset_index(drop=True)
    p = _write(df, tmp_path, fmt)
    msg = r"row 5 \(timestamp 2021-06-01 06:00:00\).*'timestamp'.*gap"
    with pytest.raises(DataError, match=msg):
        read_series(p, columns=["pv_pu"], kind="pv")


def test_nan_names_row_and_column(tmp_path: Path, fmt: str) -> None:
    df = _frame()
    df.loc[7, "pv_pu"] = np.nan
    p = _write(df, tmp_path, fmt)
    with pytest.raises(DataError, match=r"row 7 \(timestamp 2021-06-01 07:00:00\), column 'pv_pu'"):
        read_series(p, columns=["pv_pu"], kind="pv")


def test_negative_pv(tmp_path: Path, fmt: str) -> None:
    df = _frame()
    df.loc[3, "pv_pu"] = -0.1
    p = _write(df, tmp_path, fmt)
    with pytest.raises(DataError, match=r"row 3 .*column 'pv_pu': negative value"):
        read_series(p, columns=["pv_pu"], kind="pv")


def test_pv_in_mw_not_per_unit(tmp_path: Path, fmt: str) -> None:
    df = _frame()
    df.loc[10, "pv_pu"] = 250.0
    p = _write(df, tmp_path, fmt)
    with pytest.raises(DataError, match=r"row 10 .*per unit"):
        read_series(p, columns=["pv_pu"], kind="pv")


def test_wrong_length(tmp_path: Path, fmt: str) -> None:
    p = _write(_frame(10, col="price_per_mwh"), tmp_path, fmt)
    with pytest.raises(DataError, match="has 10 rows, needs at least 24"):
        read_series(p, columns=["price_per_mwh"], kind="price", min_rows=24)


def test_missing_column(tmp_path: Path, fmt: str) -> None:
    p = _write(_frame(), tmp_path, fmt)
    with pytest.raises(DataError, match="missing column"):
        read_series(p, columns=["demand"], kind="demand")


def test_price_in_per_kwh(tmp_path: Path) -> None:
    df = _frame(col="price_per_mwh")
    df["price_per_mwh"] = 0.05 + 0.1 * df["price_per_mwh"]
    p = _write(df, tmp_path, "csv")
    with pytest.raises(DataError, match=r"\$/MWh"):
        read_series(p, columns=["price_per_mwh"], kind="price")


def test_user_sources_at_quarter_hour(tmp_path: Path) -> None:
    n = 96
    ts = pd.date_range("2021-06-01", periods=n, freq="15min")
    hours = ts.hour + ts.minute / 60
    pd.DataFrame({"timestamp": ts, "demand": 2 + np.sin(hours / 24 * 2 * np.pi)}).to_csv(
        tmp_path / "d.csv", index=False)
    pd.DataFrame({"timestamp": ts, "price_per_mwh": 50 + hours}).to_csv(
        tmp_path / "p.csv", index=False)
    pd.DataFrame({"timestamp": ts, "ev_demand_mw_0": 0.05 + 0.0 * hours}).to_csv(
        tmp_path / "e.csv", index=False)
    days = pd.date_range("2021-06-01", periods=96 * 10, freq="15min")
    dh = days.hour + days.minute / 60
    pv = np.clip(np.sin((dh - 6) / 12 * np.pi), 0, None) * (0.5 + 0.05 * (days.day % 5))
    pd.DataFrame({"timestamp": days, "pv_pu": pv}).to_parquet(tmp_path / "pv.parquet")
    d = build_scenario_data(
        n_slots=n, dt_h=0.25, start_hour=0, pv_rating_mw=[0.3], station_demand_peak_mw=[0.1],
        n_static=6, n_dynamic=20, rng=np.random.default_rng(0),
        demand_source=tmp_path / "d.csv", price_source=tmp_path / "p.csv",
        pv_source=tmp_path / "pv.parquet", ev_source=tmp_path / "e.csv",
    )
    assert d.demand_multiplier.max() == pytest.approx(1.0)
    assert d.pv_errors_train.shape == (6, 96, 1)
    assert d.pv_errors_test.shape == (4, 96, 1)
    assert np.all(d.pv_forecast_mw[:20] == 0)
    assert d.disturbances_train.shape == (20, 96, 1)
    np.testing.assert_allclose(d.ev_demand_pred_mw, 0.05)


def test_a_second_ev_column_for_one_station_is_an_error(tmp_path: Path) -> None:
    ts = pd.date_range("2021-06-01", periods=24, freq="h")
    pd.DataFrame({"timestamp": ts, "ev_demand_mw_0": 0.05, "ev_demand_mw_1": 0.07}).to_csv(
        tmp_path / "e.csv", index=False)
    with pytest.raises(DataError, match=r"\['ev_demand_mw_1'\] match no element"):
        read_series(tmp_path / "e.csv", columns=["ev_demand_mw_0"], kind="ev",
                    only_prefix="ev_demand_mw_")
    with pytest.raises(DataError, match="add the missing \\[\\[stations\\]\\]"):
        build_scenario_data(
            n_slots=24, dt_h=1.0, start_hour=0, pv_rating_mw=[0.3],
            station_demand_peak_mw=[0.1], n_static=6, n_dynamic=20,
            rng=np.random.default_rng(0), ev_source=tmp_path / "e.csv",
        )


def test_messages_show_plain_numbers_not_numpy_reprs(tmp_path: Path) -> None:
    df = _frame()
    df.loc[3, "pv_pu"] = np.nan
    p = _write(df, tmp_path, "csv")
    with pytest.raises(DataError) as info:
        read_series(p, columns=["pv_pu"], kind="pv")
    assert "value nan (NaN)" in str(info.value)
    assert "np.float64" not in str(info.value)
