"""The scenario's time series in one immutable container, :class:`ScenarioData`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.data._demand import demand_multiplier
from wdrmpc.data._ev import (
    DisturbanceModel,
    PoissonSessionDisturbance,
    UniformDisturbance,
    builtin_ev_day,
    ev_demand_pred_mw,
)
from wdrmpc.data._io import read_series
from wdrmpc.data._price import price_per_mwh
from wdrmpc.data._pv import pv_days_per_unit, split_pv_days
from wdrmpc.data._time import check_builtin_resolution, hour_of_day, slot_of_day, slots_per_day
from wdrmpc.errors import DataError

if TYPE_CHECKING:
    from wdrmpc.config import ScenarioConfig

__all__ = ["EV_MODELS", "ScenarioData", "build_scenario_data", "from_config"]

EV_MODELS = ("uniform", "poisson", "acn")


@dataclass(frozen=True, eq=False)
class ScenarioData:
    """Every time series of one scenario over absolute slots ``t = 0 .. H-1``.

    Attributes
    ----------
    dt_h : float
        Slot length, h.
    hour_of_day : numpy.ndarray
        ``(H,)`` int, hour of day in which each slot starts.
    demand_multiplier : numpy.ndarray
        ``(H,)`` multiplier of the case's ``p_load`` and ``q_load``, or ``(H, n)``
        one per node (SimBench profiles, ``data.profile_source = "simbench"``).
    pv_rating_mw : numpy.ndarray
        ``(R,)``.
    pv_forecast_mw : numpy.ndarray
        ``(H, R)``, mean of the training days.
    pv_errors_train : numpy.ndarray
        ``(N_static, H, R)`` MW, training day minus forecast.
    pv_errors_test : numpy.ndarray
        ``(N_test_days, H, R)`` MW, held-out day minus forecast.
    pv_error_support : tuple of numpy.ndarray
        ``(lo, hi)``, each ``(H, R)``: ``lo = -forecast``, ``hi = rating - forecast``.
    price_per_mwh : numpy.ndarray
        ``(H,)`` charging price ``c_B(t)``.
    ev_demand_pred_mw : numpy.ndarray
        ``(H, S)`` predicted charging demand.
    disturbance_model : DisturbanceModel
        Generator of ``w`` (``.sample(rng, n)``, ``.support()``, ``.name``).
    disturbances_train : numpy.ndarray
        ``(N_dyn, H, S)`` MWh per slot, the historical set.
    station_buses : tuple of int or str
        Case bus number of each station (labels; empty if built without a config).
    pv_profile_index : numpy.ndarray or None
        ``(R,)`` int: the per-unit profile of each PV unit among the distinct ones. Units
        with the same index have collinear errors, ``xi_u = rating_u e_p``
        (``pv_errors_train[..., u] / pv_rating_mw[u]`` is the same for all of them).
        All 0 for the built-in and user PV (one weather for every unit); SimBench:
        one index per distinct capacity-weighted profile mix. None if not known.
    """

    dt_h: float
    hour_of_day: np.ndarray
    demand_multiplier: np.ndarray
    pv_rating_mw: np.ndarray
    pv_forecast_mw: np.ndarray
    pv_errors_train: np.ndarray
    pv_errors_test: np.ndarray
    pv_error_support: tuple[np.ndarray, np.ndarray]
    price_per_mwh: np.ndarray
    ev_demand_pred_mw: np.ndarray
    disturbance_model: DisturbanceModel
    disturbances_train: np.ndarray
    station_buses: tuple[int | str, ...] = ()
    pv_profile_index: np.ndarray | None = None

    @property
    def n_slots(self) -> int:
        """``H``, the number of slots (periods + horizon)."""
        return int(self.hour_of_day.shape[0])

    def sample_pv_errors_test(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` PV error sequences from the test days, with replacement.

        Parameters
        ----------
        rng : numpy.random.Generator
        n : int

        Returns
        -------
        numpy.ndarray
            ``(n, H, R)`` MW.
        """
        if int(n) != n or n < 0:
            raise DataError(f"n = {n!r} must be a whole number >= 0")
        idx = rng.integers(0, self.pv_errors_test.shape[0], size=int(n))
        return self.pv_errors_test[idx]


def _is_builtin(source: str | Path | None) -> bool:
    return source is None or (isinstance(source, str) and source == "builtin")


def _user_pv_days(path: str | Path, dt_h: float, months: tuple[int, ...]) -> np.ndarray:
    """Day samples ``(n_days, slots_per_day)`` from a user PV file (column ``pv_pu``)."""
    df = read_series(path, columns=["pv_pu"], kind="pv", dt_h=dt_h)
    per_day = slots_per_day(dt_h)
    idx = df.index
    keep = np.isin(idx.month, np.asarray(months, dtype=int))
    df = df[keep]
    if df.empty:
        raise DataError(f"{path}: no PV rows in months {months}")
    days = []
    for day, grp in df.groupby(df.index.normalize()):
        if len(grp) != per_day:
            raise DataError(f"{path}: day {day.date()} has {len(grp)} rows, a whole day at "
                            f"dt_h = {dt_h} h needs {per_day}; drop partial days")
        pos = np.round((grp.index.hour * 60 + grp.index.minute) / (dt_h * 60)).astype(int)
        row = np.empty(per_day)
        row[pos] = grp["pv_pu"].to_numpy()
        days.append(row)
    return np.asarray(days)


def build_scenario_data(
    *,
    n_slots: int,
    dt_h: float,
    start_hour: float,
    pv_rating_mw: np.ndarray | list[float] | tuple[float, ...],
    station_demand_peak_mw: np.ndarray | list[float] | tuple[float, ...],
    n_static: int,
    n_dynamic: int,
    rng: np.random.Generator,
    load_scale: float = 1.0,
    pv_weather: str = "723170TYA.CSV",
    pv_months: tuple[int, ...] = (6, 7, 8),
    ev_model: str = "uniform",
    ev_radius: float = 0.2,
    demand_source: str | Path = "builtin",
    price_source: str | Path = "builtin",
    pv_source: str | Path | None = None,
    ev_source: str | Path | None = None,
) -> ScenarioData:
    """Build every series of a scenario.

    Parameters
    ----------
    n_slots : int
        ``H = periods + horizon``.
    dt_h : float
        Slot length, h. Built-in data is hourly: any built-in source with ``dt_h != 1``
        raises :class:`DataError`.
    start_hour : float
        Hour of day of slot 0.
    pv_rating_mw : array_like
        ``(R,)`` rating of each PV unit, MW.
    station_demand_peak_mw : array_like
        ``(S,)`` peak predicted charging demand per station, MW (ignored with
        ``ev_source``).
    n_static : int
        Training PV days (``N_static``); the remaining days are the test set.
    n_dynamic : int
        Historical disturbance sequences (``N_dyn``).
    rng : numpy.random.Generator
        Drives the train/test split, then the disturbance set.
    load_scale : float, default 1.0
        Peak demand multiplier.
    pv_weather : str, default "723170TYA.CSV"
        TMY file of pvlib's data folder, or a path to a TMY2/TMY3 file.
    pv_months : tuple of int, default (6, 7, 8)
        Months whose days are PV samples.
    ev_model : {"uniform", "poisson"}
    ev_radius : float, default 0.2
        Relative radius of the uniform model.
    demand_source : "builtin" or path
        Built-in BDEW day, or a file with columns ``timestamp, demand`` (>= H rows,
        row ``t`` is slot ``t``; normalised by its peak, then times ``load_scale``).
    price_source : "builtin" or path
        Built-in synthetic day, or columns ``timestamp, price_per_mwh`` (>= H rows).
    pv_source : None or path
        None uses ``pv_weather``; a path has columns ``timestamp, pv_pu`` (per unit of
        rating), whole days, each day in ``pv_months`` one sample.
    ev_source : None or path
        None uses the built-in shape; a path has ``timestamp, ev_demand_mw_0 ..
        ev_demand_mw_{S-1}`` (>= H rows, MW, taken as given).

    Returns
    -------
    ScenarioData
    """
    if int(n_slots) != n_slots or n_slots < 1:
        raise DataError(f"n_slots = {n_slots!r} must be a whole number >= 1")
    n_slots = int(n_slots)
    hod = hour_of_day(n_slots, dt_h, start_hour)
    sod = slot_of_day(n_slots, dt_h, start_hour)

    if _is_builtin(demand_source):
        dm = demand_multiplier(n_slots=n_slots, dt_h=dt_h, start_hour=start_hour,
                               load_scale=load_scale)
    else:
        df = read_series(demand_source, columns=["demand"], kind="demand", dt_h=dt_h,
                         min_rows=n_slots)
        try:
            dm = demand_multiplier(n_slots=n_slots, dt_h=dt_h, start_hour=start_hour,
                                   load_scale=load_scale,
                                   profile=df["demand"].to_numpy()[:n_slots])
        except DataError as exc:
            raise DataError(f"data.demand = {str(demand_source)!r}: {exc}") from None

    if _is_builtin(price_source):
        price = price_per_mwh(n_slots=n_slots, dt_h=dt_h, start_hour=start_hour)
    else:
        df = read_series(price_source, columns=["price_per_mwh"], kind="price", dt_h=dt_h,
                         min_rows=n_slots)
        price = price_per_mwh(n_slots=n_slots, dt_h=dt_h, start_hour=start_hour,
                              profile=df["price_per_mwh"].to_numpy()[:n_slots])

    rating = np.asarray(pv_rating_mw, dtype=float).reshape(-1)
    if np.any(~np.isfinite(rating)) or np.any(rating < 0):
        raise DataError(f"pv_rating_mw = {rating.tolist()} must be finite and >= 0 MW")
    months = tuple(int(m) for m in pv_months)
    if pv_source is None or _is_builtin(pv_source):
        check_builtin_resolution(dt_h, "PV")
        days = pv_days_per_unit(pv_weather, months)
    else:
        days = _user_pv_days(pv_source, dt_h, months)
    hist = split_pv_days(days, int(n_static), rng)
    train = hist.train_pu[:, sod][:, :, None] * rating[None, None, :]
    test = hist.test_pu[:, sod][:, :, None] * rating[None, None, :]
    forecast = train.mean(axis=0)
    support = (-forecast, rating[None, :] - forecast)

    pred, model, w_train = ev_part(
        n_slots=n_slots, dt_h=dt_h, start_hour=start_hour,
        station_demand_peak_mw=station_demand_peak_mw, n_dynamic=n_dynamic, rng=rng,
        ev_model=ev_model, ev_radius=ev_radius, ev_source=ev_source)

    return ScenarioData(
        dt_h=float(dt_h),
        hour_of_day=hod,
        demand_multiplier=dm,
        pv_rating_mw=rating,
        pv_forecast_mw=forecast,
        pv_errors_train=train - forecast[None],
        pv_errors_test=test - forecast[None],
        pv_error_support=support,
        price_per_mwh=price,
        ev_demand_pred_mw=pred,
        disturbance_model=model,
        disturbances_train=w_train,
        pv_profile_index=np.zeros(rating.size, dtype=np.int64),
    )


def ev_part(
    *,
    n_slots: int,
    dt_h: float,
    start_hour: float,
    station_demand_peak_mw: np.ndarray | list[float] | tuple[float, ...],
    n_dynamic: int,
    rng: np.random.Generator,
    ev_model: str = "uniform",
    ev_radius: float = 0.2,
    ev_source: str | Path | None = None,
    hold_hourly: bool = False,
) -> tuple[np.ndarray, DisturbanceModel, np.ndarray]:
    """Predicted EV demand ``(H, S)``, the disturbance model and its training set.

    ``hold_hourly``: with the built-in shape and ``dt_h != 1``, hold each hour's value
    over the hour's slots instead of refusing the resolution (the SimBench scenarios).
    """
    peaks = np.asarray(station_demand_peak_mw, dtype=float).reshape(-1)
    n_st = peaks.size
    pred_before: np.ndarray | None = None
    builtin_ev = ev_source is None or _is_builtin(ev_source)
    if ev_model == "acn":
        # real ACN-Data days: prediction = mean of the training days (docs/data.md)
        from wdrmpc.data._acn import acn_model

        if not builtin_ev:
            raise DataError("data.ev_model = 'acn' builds the EV prediction from ACN-Data; "
                            "drop data.ev_csv")
        acn = acn_model(n_slots=n_slots, dt_h=dt_h, start_hour=start_hour, peaks_mw=peaks,
                        rng=rng)
        if int(n_dynamic) != n_dynamic or n_dynamic < 1:
            raise DataError(f"n_dynamic = {n_dynamic!r} must be a whole number >= 1")
        return acn.pred_mw, acn, acn.sample_train(rng, int(n_dynamic))
    if builtin_ev and hold_hourly and dt_h != 1:
        pred = builtin_ev_day()[hour_of_day(n_slots, dt_h, start_hour)][:, None] * peaks[None, :]
        if ev_model == "poisson":
            from wdrmpc.data._ev import PoissonSessionParams

            n_warm = int(np.ceil(PoissonSessionParams().stay_max_h / dt_h))
            t_h = start_hour + (np.arange(n_warm) - n_warm) * dt_h
            before_h = np.floor(t_h).astype(int) % 24
            pred_before = builtin_ev_day()[before_h][:, None] * peaks[None, :]
            model: DisturbanceModel = PoissonSessionDisturbance(pred, dt_h,
                                                                pred_before_mw=pred_before)
            return pred, model, _train(model, n_dynamic, rng)
    elif builtin_ev:
        pred = ev_demand_pred_mw(n_slots=n_slots, dt_h=dt_h, start_hour=start_hour,
                                 demand_peak_mw=peaks)
    else:
        assert ev_source is not None
        cols = [f"ev_demand_mw_{s}" for s in range(n_st)]
        df = read_series(ev_source, columns=cols, kind="ev", dt_h=dt_h, min_rows=n_slots,
                         only_prefix="ev_demand_mw_")
        pred = df[cols].to_numpy()[:n_slots]

    if ev_model == "uniform":
        model = UniformDisturbance(pred, dt_h, float(ev_radius))
    elif ev_model == "poisson":
        if ev_source is None or _is_builtin(ev_source):
            from wdrmpc.data._ev import PoissonSessionParams

            n_warm = int(np.ceil(PoissonSessionParams().stay_max_h / dt_h))
            before_h = (start_hour - n_warm + np.arange(n_warm)) % 24
            pred_before = builtin_ev_day()[before_h.astype(int)][:, None] * peaks[None, :]
        model = PoissonSessionDisturbance(pred, dt_h, pred_before_mw=pred_before)
    else:
        raise DataError(f"ev_model = {ev_model!r} is not one of {EV_MODELS}")
    return pred, model, _train(model, n_dynamic, rng)


def _train(model: DisturbanceModel, n_dynamic: int, rng: np.random.Generator) -> np.ndarray:
    if int(n_dynamic) != n_dynamic or n_dynamic < 1:
        raise DataError(f"n_dynamic = {n_dynamic!r} must be a whole number >= 1")
    return model.sample(rng, int(n_dynamic))


def _get(obj: Any, dotted: str, default: Any = None) -> Any:
    cur = obj
    for part in dotted.split("."):
        if cur is None:
            return default
        cur = getattr(cur, part, None)
    return default if cur is None else cur


def from_config(config: ScenarioConfig, rng: np.random.Generator) -> ScenarioData:
    """Build :class:`ScenarioData` from a ``wdrmpc.config.ScenarioConfig``.

    Reads ``time.{dt_h, horizon, periods, start_hour}``,
    ``pv[*].rating_mw``, ``stations[*].demand_peak_mw``,
    ``risk.{static_samples, dynamic_samples}`` and
    ``data.{demand, price, pv_weather, pv_months, pv_csv, ev_csv, ev_model, ev_radius}``;
    ``n_slots = periods + horizon``. With ``data.pv_units = "simbench"`` the PV units are
    SimBench's (:func:`expand_pv_units`); pass the same expanded config to the stages
    after this one (``wdrmpc.run`` and ``wdrmpc check`` expand it first).

    Parameters
    ----------
    config : ScenarioConfig
    rng : numpy.random.Generator

    Returns
    -------
    ScenarioData
    """
    periods, horizon = _get(config, "time.periods"), _get(config, "time.horizon")
    if periods is None or horizon is None:
        raise DataError("config.time needs periods and horizon to size the data")
    if _get(config, "data.profile_source", "builtin") == "simbench":
        return _from_simbench(config, rng)
    pv = _get(config, "pv", ()) or ()
    stations = _get(config, "stations", ()) or ()
    feeder = _get(config, "data.demand", "builtin") == "feeder"
    data = build_scenario_data(
        n_slots=int(periods) + int(horizon),
        dt_h=float(_get(config, "time.dt_h", 1.0)),
        start_hour=float(_get(config, "time.start_hour", 0)),
        pv_rating_mw=[float(u.rating_mw) for u in pv],
        station_demand_peak_mw=[float(s.demand_peak_mw) for s in stations],
        n_static=int(_get(config, "risk.static_samples", 30)),
        n_dynamic=int(_get(config, "risk.dynamic_samples", 500)),
        rng=rng,
        # the profile's shape (peak 1): grid.load_scale scales the case loads once, in
        # the stage-2 spec (applied here as well it would square)
        load_scale=1.0,
        pv_weather=str(_get(config, "data.pv_weather", "723170TYA.CSV")),
        pv_months=tuple(_get(config, "data.pv_months", (6, 7, 8))),
        ev_model=str(_get(config, "data.ev_model", "uniform")),
        ev_radius=float(_get(config, "data.ev_radius", 0.2)),
        demand_source="builtin" if feeder else _get(config, "data.demand", "builtin"),
        price_source=_get(config, "data.price", "builtin"),
        pv_source=_get(config, "data.pv_csv"),
        ev_source=_get(config, "data.ev_csv"),
    )
    if feeder:
        data = dataclasses.replace(data, demand_multiplier=_feeder_demand(config, data))
    return dataclasses.replace(data, station_buses=tuple(s.bus for s in stations))


def feeder_load_shape(config: ScenarioConfig, dt_h: float) -> np.ndarray:
    """``data.demand = "feeder"``: the three-phase feeder's own daily load shape (the
    OpenDSS ``LoadShape`` its loads follow, :func:`wdrmpc.network.daily_load_shape`),
    ``(24,)`` by hour of day; a DataError on a case that is no such feeder."""
    from wdrmpc.errors import NetworkError
    from wdrmpc.network import available_feeders, daily_load_shape

    case = str(_get(config, "case", ""))
    if case not in available_feeders() and not case.startswith("dss:"):
        raise DataError(f"data.demand = 'feeder' reads the daily load shape of a three-phase "
                        f"OpenDSS feeder; case {case!r} is not one (use 'builtin' or a file)")
    check_builtin_resolution(dt_h, "feeder demand")
    try:
        shape = daily_load_shape(case)
    except NetworkError as exc:
        raise DataError(f"data.demand = 'feeder': {exc}") from None
    return np.asarray(shape, dtype=float)[:24]


def _feeder_demand(config: ScenarioConfig, data: ScenarioData) -> np.ndarray:
    """The feeder's daily load shape (:func:`feeder_load_shape`) by hour of day, normalised
    by its peak as every demand profile is."""
    dt_h = float(data.dt_h)
    shape = feeder_load_shape(config, dt_h)
    n_slots = int(np.asarray(data.demand_multiplier).shape[0])
    hours = hour_of_day(n_slots, dt_h, float(_get(config, "time.start_hour", 0)))
    return demand_multiplier(n_slots=n_slots, dt_h=dt_h, start_hour=0.0,
                             profile=shape[np.asarray(hours, dtype=np.int64)])


def _from_simbench(config: ScenarioConfig, rng: np.random.Generator) -> ScenarioData:
    """Demand and PV from SimBench (``wdrmpc.data._simbench``); price and EV built-in/user.

    The random generator draws the PV split first, then the disturbance set (as
    :func:`build_scenario_data`).
    """
    from wdrmpc.data._simbench import simbench_scenario_parts

    mult, hod, rating, forecast, e_train, pv = simbench_scenario_parts(config, rng)
    n_slots = int(hod.shape[0])
    dt_h = float(config.time.dt_h)
    start_hour = float(config.time.start_hour)
    price_source = _get(config, "data.price", "builtin")
    if _is_builtin(price_source):
        # the built-in hourly day, each hour's price held over its slots (dt_h < 1)
        from wdrmpc.data._price import builtin_price_day

        price = price_per_mwh(n_slots=n_slots, dt_h=dt_h, start_hour=start_hour,
                              profile=builtin_price_day()[hod])
    else:
        df = read_series(price_source, columns=["price_per_mwh"], kind="price", dt_h=dt_h,
                         min_rows=n_slots)
        price = price_per_mwh(n_slots=n_slots, dt_h=dt_h, start_hour=start_hour,
                              profile=df["price_per_mwh"].to_numpy()[:n_slots])
    pred, model, w_train = ev_part(
        n_slots=n_slots, dt_h=dt_h, start_hour=start_hour,
        station_demand_peak_mw=[float(s.demand_peak_mw) for s in config.stations],
        n_dynamic=int(config.risk.dynamic_samples), rng=rng,
        ev_model=str(config.data.ev_model), ev_radius=float(config.data.ev_radius),
        ev_source=_get(config, "data.ev_csv"), hold_hourly=True)
    return ScenarioData(
        dt_h=dt_h,
        hour_of_day=hod,
        demand_multiplier=mult,
        pv_rating_mw=rating,
        pv_forecast_mw=forecast,
        pv_errors_train=e_train,
        pv_errors_test=pv.test_pu * rating,
        pv_error_support=(-forecast, rating[None, :] - forecast),
        price_per_mwh=price,
        ev_demand_pred_mw=pred,
        disturbance_model=model,
        disturbances_train=w_train,
        station_buses=tuple(s.bus for s in config.stations),
        pv_profile_index=pv.profile_index,
    )
