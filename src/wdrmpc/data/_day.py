"""One day of a backtest: the plan's data from the days before it, and the day as it came.

:func:`day_scenario` turns a :class:`~wdrmpc.data.DatedHistory` and a day ``d`` into

* the :class:`ScenarioData` the plan is made on: the PV forecast is the mean of the ``W``
  window days ``d - W .. d - 1`` (climatology of the days behind), their errors against it
  the static samples, the support from the forecast and the ratings; demand and price are
  day ``d``'s (a standard load profile and a price are known before the day); the EV
  prediction and its ``N_dyn`` historical disturbances are drawn from the model from the
  day's own stream;
* the realised day: day ``d``'s own PV against that forecast, and one disturbance sequence
  drawn from the model from another stream (:attr:`LivedDay.pv_errors`,
  :attr:`LivedDay.disturbance`).

The plan's data hold day ``d``'s PV errors as their only *test* day, so that the run's
out-of-sample estimate over extra EV draws is on the day that happened; nothing that plans
(forecast, radius, calibration, tubes, screening) reads the test days (tested). The run's
slots ``start_hour, start_hour + dt, ...`` past midnight wrap onto the same day's early
hours, as a single run's data do.

Every stream is seeded from ``(seed, the date's ordinal, purpose)``: a day gives the same
data whether the backtest ran through or resumed, and whichever days ran before it.
"""

from __future__ import annotations

import datetime as _dt
import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.data._ev import DisturbanceModel, PoissonSessionDisturbance, UniformDisturbance
from wdrmpc.data._scenario import ScenarioData, ev_part
from wdrmpc.data._time import hour_of_day, slot_of_day
from wdrmpc.errors import DataError

if TYPE_CHECKING:
    from wdrmpc.config import ScenarioConfig
    from wdrmpc.data._dated import DatedHistory

__all__ = ["LivedDay", "day_rng", "day_scenario"]

#: the purposes of a day's streams
_PLAN, _REALISED, _EVALUATION = 0, 1, 2


def day_rng(seed: int, date: str, purpose: int) -> np.random.Generator:
    """The generator of one purpose of one day (ISO ``date``; 0 plan, 1 realised day,
    2 evaluation)."""
    ordinal = _dt.date.fromisoformat(str(date)[:10]).toordinal()
    return np.random.default_rng([int(seed), ordinal, int(purpose)])


@dataclass(frozen=True, eq=False)
class LivedDay:
    """Day ``index`` of a history: the plan's data and the day as it came."""

    index: int
    date: str
    window: np.ndarray
    data: ScenarioData
    #: ``(H, R)`` MW: the day's own PV against the window's forecast
    pv_errors: np.ndarray
    #: ``(H, S)`` MWh per slot: the day's EV disturbance sequence
    disturbance: np.ndarray

    def evaluation_rng(self, seed: int) -> np.random.Generator:
        """The stream of the day's extra EV draws (its out-of-sample estimate)."""
        return day_rng(seed, self.date, _EVALUATION)


def day_scenario(config: ScenarioConfig, history: DatedHistory, day: int,
                 window: int) -> LivedDay:
    """Day ``day`` of ``history`` planned on the ``window`` days before it.

    Parameters
    ----------
    config : ScenarioConfig
        Expanded and checked (:func:`~wdrmpc.data.load_scenario`'s); its ``time``,
        ``pv``, ``stations``, ``risk.dynamic_samples`` and ``data.ev_*`` are read.
    history : DatedHistory
    day : int
        Index into ``history``.
    window : int
        ``W``: training days just before ``day``.

    Returns
    -------
    LivedDay
    """
    idx = history.window(day, window)
    t = config.time
    n_slots = int(t.periods) + int(t.horizon)
    dt_h = float(history.dt_h)
    if abs(float(t.dt_h) - dt_h) > 1e-9:
        raise DataError(f"time.dt_h = {t.dt_h} h but the dated history has {dt_h} h slots")
    start = float(t.start_hour)
    sod = slot_of_day(n_slots, dt_h, start)
    rating = np.array([float(u.rating_mw) for u in config.pv], dtype=float)
    pv = np.asarray(history.pv_pu, dtype=float)
    if pv.ndim == 3:  # one profile per unit (SimBench): the units' columns
        index = np.asarray(history.pv_profile_index, dtype=np.int64)
        if index.size != rating.size:
            raise DataError(f"the dated history has profiles for {index.size} PV units, the "
                            f"config lists {rating.size}")
        unit_pu = pv[:, :, index]
    else:
        index = np.zeros(rating.size, dtype=np.int64)
        unit_pu = pv[:, :, None]
    train = unit_pu[idx][:, sod] * rating[None, None, :]
    forecast = train.mean(axis=0)
    actual = unit_pu[day][sod] * rating[None, :]
    date = str(np.datetime64(history.dates[day], "D"))
    ev_csv = config.data.ev_csv
    if ev_csv is not None and str(ev_csv) != "builtin":  # a dated file: day d's prediction
        pred = _dated_ev(str(ev_csv), dt_h, str(history.dates[0]), history.n_days,
                         len(config.stations))[day][sod]
        model = _ev_model(config, pred, dt_h)
        w_train = model.sample(day_rng(config.seed, date, _PLAN),
                               int(config.risk.dynamic_samples))
    else:
        pred, model, w_train = ev_part(
            n_slots=n_slots, dt_h=dt_h, start_hour=start,
            station_demand_peak_mw=[float(s.demand_peak_mw) for s in config.stations],
            n_dynamic=int(config.risk.dynamic_samples),
            rng=day_rng(config.seed, date, _PLAN), ev_model=str(config.data.ev_model),
            ev_radius=float(config.data.ev_radius), hold_hourly=dt_h != 1.0)
    realised_w = model.sample(day_rng(config.seed, date, _REALISED), 1)[0]
    errors = actual - forecast
    data = ScenarioData(
        dt_h=dt_h,
        hour_of_day=hour_of_day(n_slots, dt_h, start),
        demand_multiplier=np.asarray(history.demand, dtype=float)[day][sod],
        pv_rating_mw=rating,
        pv_forecast_mw=forecast,
        pv_errors_train=train - forecast[None],
        pv_errors_test=errors[None],
        pv_error_support=(-forecast, rating[None, :] - forecast),
        price_per_mwh=np.asarray(history.price_per_mwh, dtype=float)[day][sod],
        ev_demand_pred_mw=pred,
        disturbance_model=model,
        disturbances_train=w_train,
        station_buses=tuple(s.bus for s in config.stations),
        pv_profile_index=index,
    )
    return LivedDay(index=int(day), date=date, window=idx, data=data,
                    pv_errors=errors, disturbance=np.asarray(realised_w, dtype=float))



@functools.lru_cache(maxsize=4)
def _dated_ev(path: str, dt_h: float, first: str, n_days: int, n_stations: int
              ) -> np.ndarray:
    """``(D, per_day, S)`` the predicted charging demand (MW) of each station by date, from
    a dated ``data.ev_csv`` (columns ``timestamp, ev_demand_mw_0 .. ev_demand_mw_{S-1}``)
    covering the history's dates (missing dates named)."""
    from wdrmpc.data._dated import _read_dated

    dates = np.datetime64(first, "D") + np.arange(n_days)
    cols = [_read_dated(path, f"ev_demand_mw_{s}", "ev", dt_h, "data.ev_csv", need=dates)[1]
            for s in range(n_stations)]
    out = np.stack(cols, axis=2) if cols else np.zeros((n_days, int(round(24 / dt_h)), 0))
    if np.any(out < 0):
        raise DataError(f"data.ev_csv = {path!r}: a predicted charging demand is negative")
    out.setflags(write=False)
    return out


def _ev_model(config: ScenarioConfig, pred: np.ndarray, dt_h: float) -> DisturbanceModel:
    """The disturbance model around a day's predicted demand from a dated file."""
    model = str(config.data.ev_model)
    if model == "uniform":
        return UniformDisturbance(pred, dt_h, float(config.data.ev_radius))
    if model == "poisson":
        return PoissonSessionDisturbance(pred, dt_h)
    raise DataError(f"data.ev_model = {model!r} builds its own EV prediction; with a dated "
                    "data.ev_csv use 'uniform' or 'poisson'")
