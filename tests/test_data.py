"""Tests of wdrmpc.data: PV history, demand, price, EV disturbances, bundle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wdrmpc.data import (
    BUNDLE_FILES,
    PoissonSessionDisturbance,
    ScenarioData,
    UniformDisturbance,
    build_scenario_data,
    builtin_demand_day,
    ev_demand_pred_mw,
    from_config,
    write_data_bundle,
)
from wdrmpc.errors import DataError

RATING = [0.3, 0.3, 0.2, 0.25, 0.3]


def _build(seed: int = 0, **kw: object) -> ScenarioData:
    args: dict[str, object] = dict(
        n_slots=24, dt_h=1.0, start_hour=0, pv_rating_mw=RATING,
        station_demand_peak_mw=[0.2], n_static=30, n_dynamic=500,
        rng=np.random.default_rng(seed),
    )
    args.update(kw)
    return build_scenario_data(**args)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def data() -> ScenarioData:
    return _build()


def test_shapes(data: ScenarioData) -> None:
    h, r = 24, len(RATING)
    assert data.n_slots == h
    assert data.pv_forecast_mw.shape == (h, r)
    assert data.pv_errors_train.shape == (30, h, r)
    assert data.pv_errors_test.shape == (92 - 30, h, r)
    assert data.disturbances_train.shape == (500, h, 1)
    assert data.sample_pv_errors_test(np.random.default_rng(1), 7).shape == (7, h, r)


def test_pv_zero_at_night(data: ScenarioData) -> None:
    night = np.isin(data.hour_of_day, [0, 1, 2, 3, 22, 23])
    assert np.all(data.pv_forecast_mw[night] == 0.0)
    assert np.all(data.pv_errors_train[:, night] == 0.0)
    assert np.all(data.pv_errors_test[:, night] == 0.0)
    assert data.pv_forecast_mw[data.hour_of_day == 12].min() > 0.1 * min(RATING)


def test_forecast_is_the_training_days_mean_and_errors_reconstruct_each_day() -> None:
    """From the raw TMY days and the same split: forecast + error is each day's PV output.

    A horizon that starts at 05:00 and wraps past midnight checks the hour indexing; the
    forecast must be the mean of the training days only (no test day leaks into it).
    """
    from wdrmpc.data import pv_days_per_unit, split_pv_days

    d = _build(seed=4, n_slots=30, start_hour=5)
    days = pv_days_per_unit("723170TYA.CSV", (6, 7, 8))  # (n_days, 24) per unit
    hist = split_pv_days(days, 30, np.random.default_rng(4))  # the build's first rng use
    hours = (5 + np.arange(30)) % 24
    rating = np.asarray(RATING)
    train_mw = days[hist.train_days][:, hours, None] * rating  # (N, H, R)
    test_mw = days[hist.test_days][:, hours, None] * rating
    np.testing.assert_allclose(d.pv_forecast_mw + d.pv_errors_train, train_mw, atol=1e-12)
    np.testing.assert_allclose(d.pv_forecast_mw + d.pv_errors_test, test_mw, atol=1e-12)
    np.testing.assert_allclose(d.pv_forecast_mw, train_mw.mean(axis=0), atol=1e-12)
    all_days_mean = days[:, hours, None].mean(axis=0) * rating
    assert np.abs(d.pv_forecast_mw - all_days_mean).max() > 1e-3  # differs: no leakage


def test_errors_in_support(data: ScenarioData) -> None:
    lo, hi = data.pv_error_support
    np.testing.assert_allclose(lo, -data.pv_forecast_mw)
    np.testing.assert_allclose(hi, np.asarray(RATING)[None] - data.pv_forecast_mw)
    for err in (data.pv_errors_train, data.pv_errors_test):
        assert np.all(err >= lo - 1e-12)
        assert np.all(err <= hi + 1e-12)


def test_train_test_split_disjoint() -> None:
    from wdrmpc.data import pv_days_per_unit, split_pv_days

    days = pv_days_per_unit("723170TYA.CSV")
    h = split_pv_days(days, 30, np.random.default_rng(3))
    assert set(h.train_days.tolist()).isdisjoint(h.test_days.tolist())
    assert len(h.train_days) + len(h.test_days) == days.shape[0]
    with pytest.raises(DataError, match="no test day"):
        split_pv_days(days, days.shape[0], np.random.default_rng(3))


def test_horizon_wraps_by_hour_of_day() -> None:
    d = _build(n_slots=36, start_hour=12)
    assert d.hour_of_day[0] == 12
    assert d.hour_of_day[12] == 0
    np.testing.assert_allclose(d.pv_forecast_mw[0], d.pv_forecast_mw[24])
    np.testing.assert_allclose(d.demand_multiplier[1], d.demand_multiplier[25])


def test_demand_peak_and_scale() -> None:
    assert builtin_demand_day().max() == pytest.approx(1.0)
    d = _build(load_scale=0.8)
    assert d.demand_multiplier.max() == pytest.approx(0.8)
    assert d.demand_multiplier.min() > 0.3


def test_builtin_needs_hourly() -> None:
    with pytest.raises(DataError, match="user data|your own"):
        _build(dt_h=0.5)


def test_reproducible() -> None:
    a, b, c = _build(5), _build(5), _build(6)
    np.testing.assert_array_equal(a.pv_errors_train, b.pv_errors_train)
    np.testing.assert_array_equal(a.disturbances_train, b.disturbances_train)
    assert not np.array_equal(a.pv_errors_train, c.pv_errors_train)
    assert not np.array_equal(a.disturbances_train, c.disturbances_train)
    pa = _build(5, ev_model="poisson").disturbances_train
    pb = _build(5, ev_model="poisson").disturbances_train
    np.testing.assert_array_equal(pa, pb)


def _pred() -> np.ndarray:
    return ev_demand_pred_mw(n_slots=24, dt_h=1.0, start_hour=0,
                             demand_peak_mw=np.array([0.2, 0.1]))


def test_ev_prediction_day_over_night() -> None:
    p = _pred()
    assert p[12, 0] > 3 * p[3, 0]
    assert p[:, 0].max() == pytest.approx(0.2)


def test_uniform_model_range_and_mean() -> None:
    pred = _pred()
    m = UniformDisturbance(pred, 1.0, 0.2)
    w = m.sample(np.random.default_rng(0), 20000)
    lo, hi = m.support()
    np.testing.assert_allclose(hi, 0.2 * pred)
    assert np.all(w >= lo)
    assert np.all(w <= hi)
    assert np.abs(w).max() > 0.19 * pred.max()
    se = (0.2 * pred / np.sqrt(3)) / np.sqrt(w.shape[0])
    assert np.all(np.abs(w.mean(axis=0)) < 5 * se + 1e-15)


def test_poisson_model_skewed_mean_zero_bounded() -> None:
    pred = _pred()
    m = PoissonSessionDisturbance(pred, 1.0)
    assert m.name == "poisson"
    n = 8000
    w = m.sample(np.random.default_rng(11), n)
    lo, hi = m.support()
    assert np.all(np.isfinite(lo))
    assert np.all(np.isfinite(hi))
    assert np.all(w >= lo - 1e-12)
    assert np.all(w <= hi + 1e-12)
    sd = w.std(axis=0)
    z = (w.mean(axis=0)) / (sd / np.sqrt(n))
    assert np.abs(z).max() < 5.0, "mean of w is not 0 within sampling error"
    skew = (((w - w.mean(axis=0)) / sd) ** 3).mean(axis=0)
    assert skew.mean() < -0.15, "session model should give skewed (negative) errors"


def test_unknown_ev_model() -> None:
    with pytest.raises(DataError, match="ev_model"):
        _build(ev_model="gauss")


def test_bundle_writes_all_files(tmp_path: Path, data: ScenarioData) -> None:
    import pandas as pd

    paths = write_data_bundle(data, tmp_path / "bundle")
    assert [p.name for p in paths] == list(BUNDLE_FILES)
    for p in paths:
        assert p.is_file()
        assert p.stat().st_size > 0
    prof = pd.read_csv(paths[0])
    assert len(prof) == data.n_slots
    assert {"hour_of_day", "demand_multiplier", "price_per_mwh", "pv_forecast_mw_0",
            "ev_demand_pred_mw_0"} <= set(prof.columns)
    dist = pd.read_csv(paths[3])
    assert list(dist.columns) == ["sample", "slot", "station", "w_mwh"]
    assert len(dist) == 500 * 24
    tr = pd.read_csv(paths[1])
    assert len(tr) == 30 * 24 * len(RATING)


def test_from_config_getattr() -> None:
    from types import SimpleNamespace as NS

    cfg = NS(
        time=NS(dt_h=1.0, horizon=12, periods=12, start_hour=6),
        grid=NS(load_scale=0.9),
        pv=(NS(bus=6, rating_mw=0.3), NS(bus=16, rating_mw=0.2)),
        stations=(NS(bus=2, demand_peak_mw=0.15),),
        risk=NS(static_samples=20, dynamic_samples=50),
        data=NS(demand="builtin", price="builtin", pv_weather="723170TYA.CSV", pv_months=(7,),
                pv_csv=None, ev_csv=None, ev_model="uniform", ev_radius=0.1),
    )
    d = from_config(cfg, np.random.default_rng(0))
    assert d.n_slots == 24
    assert d.hour_of_day[0] == 6
    assert d.pv_errors_train.shape == (20, 24, 2)
    assert d.pv_errors_test.shape == (31 - 20, 24, 2)
    assert d.disturbances_train.shape == (50, 24, 1)
    # the multiplier is the profile's shape (peak 1): grid.load_scale scales the case loads
    # once, in the stage-2 spec (it was applied in both places, squaring it)
    assert d.demand_multiplier.max() == pytest.approx(1.0)


# ------------------------------------------------------------------ PV cache
@pytest.fixture
def pv_module(monkeypatch: pytest.MonkeyPatch):
    """wdrmpc.data._pv with its in-process cache emptied before and after the test."""
    from wdrmpc.data import _pv

    _pv._yearly_pu.cache_clear()
    yield _pv
    _pv._yearly_pu.cache_clear()


def test_pv_cache_returns_the_computed_arrays(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             pv_module) -> None:
    """The cached yearly PV array is the pvlib computation to the bit, read back without
    computing again; another weather file gets its own entry."""
    pv = pv_module
    monkeypatch.setenv("WDRMPC_CACHE_DIR", str(tmp_path))
    path = str(pv.tmy_path("723170TYA.CSV"))
    computed = pv._compute_yearly_pu(path)
    first = pv._yearly_pu(path)  # computes and writes the cache entry
    entries = list(tmp_path.glob("pv-*.npz"))
    assert entries == [pv._cache_file(path)]
    calls: list[str] = []
    monkeypatch.setattr(pv, "_compute_yearly_pu", calls.append)
    pv._yearly_pu.cache_clear()
    again = pv._yearly_pu(path)  # from the file: no computation
    assert calls == []
    for a, b, c in zip(computed, first, again, strict=True):
        assert a.dtype == b.dtype == c.dtype
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
        assert not c.flags.writeable
    assert pv._cache_file(str(pv.tmy_path("703165TY.csv"))) != entries[0]


def test_pv_cache_key_follows_the_file_and_a_bad_entry_is_recomputed(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, pv_module) -> None:
    pv = pv_module
    cache = tmp_path / "cache"
    monkeypatch.setenv("WDRMPC_CACHE_DIR", str(cache))
    src = pv.tmy_path("723170TYA.CSV")
    copy = tmp_path / "copy.csv"
    copy.write_bytes(src.read_bytes())
    assert pv._cache_file(str(copy)) == pv._cache_file(str(src))  # content, not name
    text = src.read_text().splitlines(keepends=True)
    text[10] = text[10].replace(",", ", ", 1)  # one more byte: another entry
    copy.write_text("".join(text))
    assert pv._cache_file(str(copy)) != pv._cache_file(str(src))
    entry = pv._cache_file(str(src))
    assert entry is not None
    cache.mkdir()
    entry.write_bytes(b"not an npz file")
    pu, months = pv._yearly_pu(str(src))
    np.testing.assert_array_equal(pu, pv._compute_yearly_pu(str(src))[0])
    with np.load(entry) as z:  # written again, whole
        np.testing.assert_array_equal(z["pu"], pu)
        np.testing.assert_array_equal(z["months"], months)


def test_pv_cache_off_writes_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                     pv_module) -> None:
    pv = pv_module
    monkeypatch.setenv("WDRMPC_CACHE_DIR", "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))
    assert pv.cache_dir() is None
    pu, _ = pv._yearly_pu(str(pv.tmy_path("723170TYA.CSV")))
    assert pu.shape == (365, 24)
    assert list(tmp_path.rglob("*")) == []
    monkeypatch.delenv("WDRMPC_CACHE_DIR")
    assert pv.cache_dir() == tmp_path / "wdrmpc"


def test_pv_from_the_cache_does_not_import_pvlib(tmp_path: Path) -> None:
    """A fresh interpreter that finds the entry never imports pvlib (nor scipy.optimize)."""
    import os
    import subprocess
    import sys

    code = ("import sys; from wdrmpc.data import pv_days_per_unit; "
            "d = pv_days_per_unit('723170TYA.CSV'); "
            "print(d.shape, 'pvlib' in sys.modules, 'scipy.optimize' in sys.modules)")
    env = {**os.environ, "WDRMPC_CACHE_DIR": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, env=env).stdout.strip() for _ in range(2)]
    assert runs == ["(92, 24) True True", "(92, 24) False False"]
