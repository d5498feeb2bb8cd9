"""SimBench profiles (wdrmpc.data._simbench) and the built-in simbench-mv-rural scenario."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pandapower")
pytest.importorskip("simbench")

from wdrmpc.config import load_config, with_overrides  # noqa: E402
from wdrmpc.data import _simbench as sbd  # noqa: E402
from wdrmpc.data import from_config  # noqa: E402
from wdrmpc.errors import DataError  # noqa: E402
from wdrmpc.network import bus_map, load_network  # noqa: E402
from wdrmpc.network._pandapower import simbench_net  # noqa: E402

CASE = "simbench:1-MV-rural--0-sw"


@pytest.fixture(scope="module")
def year() -> sbd.SimbenchYear:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return sbd.simbench_year(CASE)


@pytest.fixture(scope="module")
def config() -> object:
    return load_config("simbench-mv-rural")


def test_year_shape(year: sbd.SimbenchYear) -> None:
    assert year.n_steps == 35136
    assert year.n_days == 366


def test_demand_multiplier_equals_simbench_absolute_values(year: sbd.SimbenchYear) -> None:
    """Per-node demand against p_mw x profile computed straight from the pandapower net."""
    net = simbench_net("1-MV-rural--0-sw")
    network = load_network(CASE)
    day, start = sbd.day_index("2016-06-18"), 8
    m = sbd.simbench_demand_multiplier(year, day=day, n_slots=30, dt_h=1.0, start_hour=start)
    assert m.shape == (30, network.n_nodes)
    bm = bus_map(net)
    lp = net.profiles["load"]
    expect = np.zeros((30, network.n_nodes))
    for _, ld in net.load.iterrows():
        col = lp[f"{ld['profile']}_pload"].to_numpy()
        first = day * 96 + start * 4
        rows = first + np.arange(30 * 4)  # runs past midnight into the next day
        hourly = col[rows].reshape(30, 4).mean(axis=1)
        expect[:, network.node_index(bm[int(ld["bus"])])] += ld["p_mw"] * ld["scaling"] * hourly
    np.testing.assert_allclose(m * network.p_load[None, :], expect, rtol=1e-6, atol=1e-9)
    # the quarter-hour resolution averages back to the hourly one
    q = sbd.simbench_demand_multiplier(year, day=day, n_slots=120, dt_h=0.25, start_hour=start)
    np.testing.assert_allclose(q.reshape(30, 4, -1).mean(axis=1), m, rtol=1e-6)
    with pytest.raises(DataError, match="multiple of 0.25"):
        sbd.simbench_demand_multiplier(year, day=day, n_slots=4, dt_h=0.1, start_hour=0)


def test_pv_split_forecast_and_distinct_units(year: sbd.SimbenchYear, config: object) -> None:
    buses = [u.bus for u in config.pv]  # type: ignore[attr-defined]
    day = sbd.day_index("2016-06-18")
    pv = sbd.simbench_pv_samples(year, pv_buses=buses, day=day, n_slots=24, dt_h=1.0,
                                 start_hour=8, months=(5, 6, 7, 8), n_static=40,
                                 rng=np.random.default_rng(3))
    assert set(pv.train_days).isdisjoint(pv.test_days)
    assert day not in set(pv.train_days) | set(pv.test_days)
    assert len(pv.train_days) + len(pv.test_days) == 123 - 1  # May-Aug minus the run day
    # forecast: mean of the June training days (the run day's month) per slot and unit
    june = (pv.train_days >= 152) & (pv.train_days < 182)
    raw = sbd.unit_profiles(year, buses)
    rows = sbd._slot_rows(0, 24, 1.0, 8)
    days = pv.train_days[june]
    samples = raw[days[:, None, None] * 96 + rows[None]].mean(axis=2)
    np.testing.assert_allclose(pv.forecast_pu, samples.mean(axis=0), atol=1e-12)
    # distinct units: different error columns, correlated but not identical
    e = pv.train_pu[:, 4, :]  # noon
    corr = np.corrcoef(e.T)
    off = corr[~np.eye(len(buses), dtype=bool)]
    assert np.all(off < 0.999), corr
    assert np.all(off > 0.0), corr
    for a in range(len(buses)):
        for b in range(a + 1, len(buses)):
            assert not np.allclose(pv.train_pu[..., a], pv.train_pu[..., b])
    assert pv.clipped_fraction < 0.05


def test_pv_bus_without_pv_is_named(year: sbd.SimbenchYear) -> None:
    with pytest.raises(DataError, match="bus 2: SimBench .* no PV generator"):
        sbd.simbench_pv_samples(year, pv_buses=[2], day=170, n_slots=24, dt_h=1.0, start_hour=0,
                                months=(6,), n_static=5, rng=np.random.default_rng(0))


def test_dispatchable_units_are_biomass_and_hydro() -> None:
    units = sbd.dispatchable_units(CASE)
    assert [(b, t) for b, t, _ in units] == [(44, "Hydro_MV"), (46, "Biomass_MV"),
                                            (59, "Biomass_MV"), (61, "Biomass_MV")]
    assert sum(p for *_, p in units) == pytest.approx(1.325)


def test_from_config_simbench(config: object) -> None:
    data = from_config(config, np.random.default_rng(0))
    network = load_network(CASE)
    h = config.time.periods + config.time.horizon  # type: ignore[attr-defined]
    assert data.demand_multiplier.shape == (h, network.n_nodes)
    assert data.pv_errors_train.shape == (30, h, 5)
    lo, hi = data.pv_error_support
    assert np.all(data.pv_errors_train >= lo - 1e-12)
    assert np.all(data.pv_errors_train <= hi + 1e-12)
    # the paper's N = 100 static samples fit into May-August
    big = from_config(with_overrides(config, static_samples=100), np.random.default_rng(0))
    assert big.pv_errors_train.shape[0] == 100
    assert big.pv_errors_test.shape[0] == 122 - 100


def test_simbench_mv_rural_short_run_is_feasible_under_ac() -> None:
    import wdrmpc
    from wdrmpc.evaluation import ac_validate
    from wdrmpc.simulation import soft_periods

    res = wdrmpc.run("simbench-mv-rural", periods=4, tests=200, rounds=2)
    assert res.loop.pg.shape[0] == 4
    assert soft_periods(res.loop) == []
    ac = ac_validate(res, n_scenarios=300, rng=1)
    assert ac.reliability_ac == 1.0
    assert ac.diverged == 0
    assert ac.max_abs_dv_pu < 2e-3


@pytest.mark.slow
def test_simbench_mv_rural_default_run_feasible_and_ac_valid() -> None:
    """The whole default run: no soft period, every AC voltage inside the limits."""
    import wdrmpc
    from wdrmpc.evaluation import ac_validate
    from wdrmpc.simulation import soft_periods

    res = wdrmpc.run("simbench-mv-rural", tests=1000, rounds=5)
    assert res.loop.pg.shape[0] == 12
    assert soft_periods(res.loop) == []
    assert res.summary.reliability.voltage == 1.0
    ac = ac_validate(res, n_scenarios=2000, rng=1)
    assert ac.reliability_ac == 1.0
    assert ac.max_abs_dv_pu < 1e-3  # docs/network.md: 3.3e-4


def test_simbench_quarter_hour_run_end_to_end() -> None:
    """time.dt_h = 0.25: SimBench's own 15-min rows, hourly price/EV held per quarter."""
    from dataclasses import replace

    import wdrmpc
    from wdrmpc.evaluation import ac_validate
    from wdrmpc.simulation import soft_periods

    cfg = load_config("simbench-mv-rural")
    cfg = replace(cfg, time=replace(cfg.time, dt_h=0.25, periods=4, horizon=8))
    res = wdrmpc.run(cfg, tests=100, rounds=2)
    data = res.data
    assert data.demand_multiplier.shape[0] == 12
    # 15-min demand differs within the hour; the built-in price is held over it
    assert not np.allclose(data.demand_multiplier[0], data.demand_multiplier[1])
    np.testing.assert_allclose(data.price_per_mwh[:4], data.price_per_mwh[0])
    assert soft_periods(res.loop) == []
    assert ac_validate(res, n_scenarios=100, rng=1).reliability_ac == 1.0
