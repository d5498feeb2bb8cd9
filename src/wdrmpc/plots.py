"""Figures of a closed-loop run (matplotlib ``Figure`` objects, no pyplot state)."""

from __future__ import annotations

from typing import Any

__all__ = [
    "figure_grid", "plot_charging_power", "plot_power", "plot_soc", "power_panel", "soc_panel",
    "time_axis",
]


def figure_grid(n_rows: int, n_cols: int = 1, height: float = 2.8, width: float = 8.0) -> Any:
    """A constrained-layout figure and its (n_rows, n_cols) array of axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height * n_rows), layout="constrained")
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    return fig, axes


def soc_panel(ax: Any, ds: Any, i: int, soc_min: float, soc_max: float) -> None:
    """Station ``i`` of trajectories ``ds``: nominal SoC, its tube, Z(k) and the limits."""
    t = ds["time_edge"].values
    z = ds["soc_mwh"].values[:, i]
    ax.fill_between(t, z + ds["tube_lo_mwh"].values[:, i], z + ds["tube_hi_mwh"].values[:, i],
                    alpha=0.3, label="nominal + tube")
    ax.plot(t, z, "k-", label="nominal SoC z")
    ax.step(t, ds["z_lo_mwh"].values[:, i], "g--", where="mid", label="tightened set Z(k)")
    ax.step(t, ds["z_hi_mwh"].values[:, i], "g--", where="mid")
    ax.axhline(soc_min, color="r", lw=0.8, label="SoC limits")
    ax.axhline(soc_max, color="r", lw=0.8)
    ax.set_ylabel("SoC (MWh)")


def _held(values: Any) -> Any:
    """A per-slot series with its last value repeated: drawn over ``time_edge`` with
    ``where="post"``, the last slot's step is drawn to its end like the others."""
    import numpy as np

    v = np.asarray(values)
    return np.append(v, v[-1:])


def time_axis(ax: Any, ds: Any) -> None:
    """Clock time of day on the x axis (x: hours from ``ds.attrs['start_hour']``); without
    that attribute (trajectories written before it existed), hours from the start."""
    from wdrmpc.data import clock_axis

    if "start_hour" not in ds.attrs:
        ax.set_xlabel("time (h from the start)")
        return
    clock_axis(ax, float(ds.attrs["start_hour"]))


def power_panel(ax: Any, ds: Any, i: int, p_min: float, p_max: float) -> None:
    """Station ``i`` of trajectories ``ds``: nominal battery power, V(k) and the limits."""
    t = ds["time_edge"].values
    ax.step(t, _held(ds["pb_mw"].values[:, i]), "k-", where="post", label="nominal P^B")
    ax.step(t, _held(ds["v_lo_mw"].values[:, i]), "g--", where="post", label="tightened V(k)")
    ax.step(t, _held(ds["v_hi_mw"].values[:, i]), "g--", where="post")
    ax.axhline(p_min, color="r", lw=0.8, label="power limits")
    ax.axhline(p_max, color="r", lw=0.8)
    ax.set_ylabel("P^B (MW)")


def plot_soc(result: Any) -> Any:
    """Nominal SoC, the tube around it, the tightened set Z(k) and the physical limits."""
    ds = result.trajectories
    cfg = result.loop.config
    fig, axes = figure_grid(len(cfg.stations))
    for i, (ax, st) in enumerate(zip(axes[:, 0], cfg.stations, strict=True)):
        soc_panel(ax, ds, i, st.soc_min_mwh, st.capacity_mwh)
        ax.set_title(f"station at bus {st.bus} ({cfg.method.value})")
        time_axis(ax, ds)
    axes[0, 0].legend(loc="best", fontsize=7)
    return fig


def plot_charging_power(result: Any) -> Any:
    """Nominal battery power with the tightened set V(k) and the physical limits."""
    ds = result.trajectories
    cfg = result.loop.config
    fig, axes = figure_grid(len(cfg.stations))
    for i, (ax, st) in enumerate(zip(axes[:, 0], cfg.stations, strict=True)):
        power_panel(ax, ds, i, -st.p_discharge_max_mw, st.p_charge_max_mw)
        ax.set_title(f"station at bus {st.bus}")
        time_axis(ax, ds)
    axes[0, 0].legend(loc="best", fontsize=7)
    return fig


def plot_power(result: Any) -> Any:
    """Demand, DG generation, substation import, PV forecast and charging demand."""
    ds = result.trajectories
    fig, axes = figure_grid(1, height=3.6)
    ax = axes[0, 0]
    t = ds["time"].values
    ax.plot(t, ds["demand_mw"].values, label="demand (without EVs)")
    ax.plot(t, ds["pg_mw"].values.sum(axis=1), label="DG generation")
    ax.plot(t, ds["p_substation_mw"].values, label="substation import")
    ax.plot(t, ds["pv_forecast_mw"].values.sum(axis=1), label="PV forecast")
    ax.plot(t, ds["ev_demand_pred_mw"].values.sum(axis=1) + ds["pb_mw"].values.sum(axis=1),
            label="charging stations (grid side)")
    ax.axhline(0, color="k", lw=0.5)
    time_axis(ax, ds)
    ax.set_ylabel("MW")
    ax.set_title(f"{ds.attrs.get('case', '')} {ds.attrs.get('method', '')}: demand, generation "
                 "and PV")
    ax.legend(fontsize=7)
    return fig
