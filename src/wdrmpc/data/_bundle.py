"""Write a :class:`ScenarioData` to a folder of CSV files and a figure."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.data._scenario import ScenarioData
from wdrmpc.data._time import clock_axis

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = ["BUNDLE_FILES", "plot_profiles", "profiles_frame", "write_data_bundle"]

BUNDLE_FILES = ("profiles.csv", "pv_errors_train.csv", "pv_errors_test.csv",
                "disturbances.csv", "profiles.png")


def _errors_long(err: np.ndarray, hod: np.ndarray) -> pd.DataFrame:
    import pandas as pd

    n, h, r = err.shape
    s, t, u = np.meshgrid(np.arange(n), np.arange(h), np.arange(r), indexing="ij")
    return pd.DataFrame({
        "sample": s.ravel(), "slot": t.ravel(), "hour_of_day": hod[t.ravel()],
        "pv_unit": u.ravel(), "error_mw": err.ravel(),
    })


def profiles_frame(data: ScenarioData) -> pd.DataFrame:
    """One row per slot: hour of day, demand multiplier, PV forecast, price, EV demand.

    Parameters
    ----------
    data : ScenarioData

    Returns
    -------
    pandas.DataFrame
    """
    import pandas as pd

    mult = np.asarray(data.demand_multiplier)
    df = pd.DataFrame({"slot": np.arange(data.n_slots), "hour_of_day": data.hour_of_day})
    if mult.ndim == 1:
        df["demand_multiplier"] = mult
    else:  # one multiplier per node (SimBench profiles): columns by node index
        for k in range(mult.shape[1]):
            df[f"demand_multiplier_{k}"] = mult[:, k]
    for r in range(data.pv_forecast_mw.shape[1]):
        df[f"pv_forecast_mw_{r}"] = data.pv_forecast_mw[:, r]
    df["price_per_mwh"] = data.price_per_mwh
    for s in range(data.ev_demand_pred_mw.shape[1]):
        df[f"ev_demand_pred_mw_{s}"] = data.ev_demand_pred_mw[:, s]
    return df


def plot_profiles(data: ScenarioData) -> Figure:
    """Four panels: demand; PV forecast with its error band; price; EV demand with band.

    The PV band spans the training errors' 5-95 % range around the forecast (total of all
    units); the EV band is the 5-95 % range of the historical disturbances turned into
    demand, ``pred - w / dt``, with the support's edges dotted.

    Parameters
    ----------
    data : ScenarioData

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    t = np.arange(data.n_slots)
    fig = Figure(figsize=(9, 8), layout="constrained")
    ax = fig.subplots(4, 1, sharex=True)
    mult = np.asarray(data.demand_multiplier)
    if mult.ndim == 1:
        ax[0].plot(t, mult, color="k")
    else:
        loaded = mult[:, mult.max(axis=0) > 0]
        ax[0].plot(t, loaded, color="0.7", lw=0.5)
        ax[0].plot(t, loaded.mean(axis=1), color="k", label="mean over loaded nodes")
        ax[0].legend(loc="upper right", fontsize="small")
    ax[0].set_ylabel("demand multiplier")
    fc = data.pv_forecast_mw.sum(axis=1)
    tot = data.pv_errors_train.sum(axis=2)
    ax[1].plot(t, fc, color="tab:orange", label="forecast (train mean)")
    ax[1].fill_between(t, fc + np.quantile(tot, 0.05, axis=0), fc + np.quantile(tot, 0.95, axis=0),
                       color="tab:orange", alpha=0.3, label="5-95 % of training days")
    ax[1].set_ylabel("PV total (MW)")
    ax[1].legend(loc="upper right", fontsize="small")
    ax[2].step(t, data.price_per_mwh, where="post", color="tab:blue")
    ax[2].set_ylabel("price ($/MWh)")
    lo, hi = data.disturbance_model.support()
    w = data.disturbances_train
    buses = data.station_buses
    for s in range(data.ev_demand_pred_mw.shape[1]):
        pred = data.ev_demand_pred_mw[:, s]
        name = f"station at bus {buses[s]}" if s < len(buses) else f"station {s}"
        line = ax[3].plot(t, pred, label=name)[0]
        q05, q95 = np.quantile(w[:, :, s], [0.05, 0.95], axis=0) / data.dt_h
        ax[3].fill_between(t, pred - q95, pred - q05, color=line.get_color(), alpha=0.25)
        ax[3].plot(t, pred - hi[:, s] / data.dt_h, ls=":", color=line.get_color())
        ax[3].plot(t, pred - lo[:, s] / data.dt_h, ls=":", color=line.get_color())
    ax[3].set_ylabel(f"EV demand (MW)\n[{data.disturbance_model.name}: 5-95 %, support dotted]")
    clock_axis(ax[3], float(data.hour_of_day[0]), data.dt_h)
    ax[3].legend(loc="upper right", fontsize="small")
    return fig


def write_data_bundle(data: ScenarioData, out_dir: str | Path) -> list[Path]:
    """Write ``profiles.csv``, ``pv_errors_{train,test}.csv``, ``disturbances.csv`` and
    ``profiles.png`` into ``out_dir`` (created if needed).

    Parameters
    ----------
    data : ScenarioData
    out_dir : str or pathlib.Path

    Returns
    -------
    list of pathlib.Path
        The files written, in :data:`BUNDLE_FILES` order.
    """
    import pandas as pd

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / name for name in BUNDLE_FILES]
    profiles_frame(data).to_csv(paths[0], index=False)
    _errors_long(data.pv_errors_train, data.hour_of_day).to_csv(paths[1], index=False)
    _errors_long(data.pv_errors_test, data.hour_of_day).to_csv(paths[2], index=False)
    w = data.disturbances_train
    n, h, s = w.shape
    i, t, k = np.meshgrid(np.arange(n), np.arange(h), np.arange(s), indexing="ij")
    pd.DataFrame({"sample": i.ravel(), "slot": t.ravel(), "station": k.ravel(),
                  "w_mwh": w.ravel()}).to_csv(paths[3], index=False)
    fig = plot_profiles(data)
    fig.savefig(paths[4], dpi=110)
    return paths
