"""Figures 2-7 from the cached point records (``matplotlib.figure.Figure``, no pyplot)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from wdrmpc.plots import figure_grid, power_panel, soc_panel, time_axis

__all__ = ["fig2", "fig3", "fig4", "fig5", "fig_soc", "fig_charging_power"]

Records = Mapping[str, Sequence[Mapping[str, Any]]]
_CASES = ("38", "94")


def fig2(table2: pd.DataFrame) -> Any:
    """Operational cost vs N: exact, accelerated (Lipschitz) and projected."""
    fig, axes = figure_grid(1, 2, height=3.4, width=10)
    for ax, case in zip(axes[0], _CASES, strict=True):
        sub = table2[table2["case"] == f"{case}-bus"]
        for form, marker in (("exact", "o-"), ("lipschitz", "s--"), ("projected", "^:")):
            d = sub[sub["formulation"] == form].sort_values("N")
            if len(d):
                ax.plot(d["N"], d["cost_total"], marker, label=form)
        ax.set_xlabel("static sample size N")
        ax.set_ylabel("applied cost over the run ($)")
        ax.set_title(f"{case}-bus, Tc = 16")
        ax.legend(fontsize=8)
    return fig


def fig3(records: Records) -> Any:
    """Out-of-sample reliability vs the dynamic sample size."""
    fig, axes = figure_grid(1, 2, height=3.4, width=10)
    for ax, case in zip(axes[0], _CASES, strict=True):
        recs = sorted(records.get(f"fig3-{case}", ()),
                      key=lambda r: r["swept"]["dynamic_samples"])
        n = [r["swept"]["dynamic_samples"] for r in recs]
        rel = [r["result"]["summary"]["reliability"]["joint"] for r in recs]
        ci = [r["result"]["summary"]["reliability"]["ci95"]["joint"] for r in recs]
        soc = [r["result"]["summary"]["reliability"]["soc"] for r in recs]
        ax.errorbar(n, rel, yerr=ci, fmt="o-", capsize=3, label="joint")
        ax.plot(n, soc, "s--", label="SoC only")
        ax.set_xscale("log")
        ax.set_xlabel("dynamic sample size")
        ax.set_ylabel("reliability")
        ax.set_title(f"{case}-bus WDR-MPC")
        ax.legend(fontsize=8)
    return fig


def fig4(records: Records) -> Any:
    """Out-of-sample reliability of Static, Normal MPC, SAA-MPC and WDR-MPC."""
    fig, axes = figure_grid(1, 2, height=3.4, width=10)
    families = ("joint", "soc", "charging_power", "voltage")
    for ax, case in zip(axes[0], _CASES, strict=True):
        recs = records.get(f"fig4-{case}", ())
        methods = [r["swept"]["method"] for r in recs]
        x = np.arange(len(methods))
        width = 0.8 / len(families)
        for i, fam in enumerate(families):
            vals = [r["result"]["summary"]["reliability"][fam] for r in recs]
            ax.bar(x + (i - 1.5) * width, vals, width, label=fam)
        ax.set_xticks(x, methods)
        ax.set_ylim(0, 1.05)
        n = recs[0]["result"]["summary"]["n_tests"] if recs else 0
        ax.set_title(f"{case}-bus, {n} tests per method")
        ax.set_ylabel("reliability")
        ax.legend(fontsize=7, loc="lower right")
    return fig


def _ds(record: Mapping[str, Any]) -> Any:
    import xarray as xr

    return xr.Dataset.from_dict(record["result"]["trajectories"])


def fig5(record: Mapping[str, Any]) -> Any:
    """Demand, generation and PV of one 38-bus run."""
    ds = _ds(record)
    fig, axes = figure_grid(1, height=3.0)
    ax = axes[0, 0]
    t = ds["time"].values
    ev = ds["ev_demand_pred_mw"].values.sum(axis=1) + ds["pb_mw"].values.sum(axis=1)
    ax.plot(t, ds["demand_mw"].values, "k-", label="load demand")
    ax.plot(t, ev, "m-", label="charging stations (pred. + P^B)")
    ax.plot(t, ds["pg_mw"].values.sum(axis=1), "b-", label="DG generation")
    ax.plot(t, ds["p_substation_mw"].values, "c--", label="substation import")
    ax.plot(t, ds["pv_forecast_mw"].values.sum(axis=1), "y-", label="PV (forecast)")
    time_axis(ax, ds)
    ax.set_ylabel("MW")
    ax.set_title(f"{ds.attrs.get('case', '')}: demand, generation and PV")
    ax.legend(fontsize=7)
    return fig


def fig_soc(record: Mapping[str, Any], soc_limits: Sequence[tuple[float, float]]) -> Any:
    """SoC with its tube and bounds, per station."""
    ds = _ds(record)
    n_st = ds.sizes["station"]
    fig, axes = figure_grid(n_st, height=2.6)
    for i in range(n_st):
        soc_panel(axes[i, 0], ds, i, *soc_limits[i])
        axes[i, 0].set_title(f"station at bus {ds['station'].values[i]}")
        time_axis(axes[i, 0], ds)
    axes[0, 0].legend(fontsize=7)
    return fig


def fig_charging_power(record: Mapping[str, Any],
                       power_limits: Sequence[tuple[float, float]]) -> Any:
    """Battery power with its tightened and physical bounds, per station."""
    ds = _ds(record)
    n_st = ds.sizes["station"]
    fig, axes = figure_grid(n_st, height=2.6)
    for i in range(n_st):
        power_panel(axes[i, 0], ds, i, *power_limits[i])
        axes[i, 0].set_title(f"station at bus {ds['station'].values[i]}")
        time_axis(axes[i, 0], ds)
    axes[0, 0].legend(fontsize=7)
    return fig
