"""Figures 2-7 from the cached point records (``matplotlib.figure.Figure``, no pyplot)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from wdrmpc.experiments._tables import summary_of
from wdrmpc.plots import figure_grid, power_panel, soc_panel, time_axis

__all__ = ["fig2", "fig3", "fig4", "fig5", "fig_frontier", "fig_soc", "fig_charging_power"]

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
        rels = [summary_of(r).reliability for r in recs]
        rel = [x.joint for x in rels]
        ci = [x.ci95["joint"] for x in rels]
        soc = [x.soc for x in rels]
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
            vals = [summary_of(r).reliability.rate(fam) for r in recs]
            ax.bar(x + (i - 1.5) * width, vals, width, label=fam)
        ax.set_xticks(x, methods)
        ax.set_ylim(0, 1.05)
        n = summary_of(recs[0]).n_tests if recs else 0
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
    ax.plot(t, ev, "m-", label="charging stations (pred. + battery power)")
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


def fig_frontier(records: Records, table: pd.DataFrame) -> Any:
    """Cost against out-of-sample joint reliability: each method a curve over its knob
    (means over the seeds of each knob value), the fixed variants as points."""
    fig, axes = figure_grid(1, 2, height=3.6, width=11)
    labels: list[Any] = []
    for ax, case in zip(axes[0], _CASES, strict=True):
        for key in sorted(k for k in records if k.startswith(f"frontier-{case}-")):
            recs = records[key]
            if not recs:
                continue
            knob = next(k for k in recs[0]["swept"] if k not in ("variant", "seed"))
            pts: dict[Any, list[tuple[float, float]]] = {}
            for r in recs:
                s = summary_of(r)
                pts.setdefault(r["swept"][knob], []).append((s.reliability.joint, s.cost.total))
            xs = sorted(pts)
            rel = [float(np.mean([p[0] for p in pts[x]])) for x in xs]
            cost = [float(np.mean([p[1] for p in pts[x]])) for x in xs]
            line = ax.plot(rel, cost, "o-", label=f"{recs[0]['swept']['variant']} ({knob})")[0]
            for x, rr, cc in zip(xs, rel, cost, strict=True):
                labels.append(ax.annotate(f"{x:g}", (rr, cc), fontsize=6,
                                          color=line.get_color(), xytext=(2, 2),
                                          textcoords="offset points"))
        sub = table[table["case"] == f"{case}-bus"] if len(table) else table
        for row in sub.itertuples(index=False):
            if row.variant in ("robust", "wdr-joint-bonferroni"):
                ax.plot(row.mean_joint, row.mean_cost, "k^" if row.variant == "robust" else "kv",
                        label=f"{row.variant} (10-seed mean)" if row.seeds >= 10
                        else f"{row.variant} ({row.seeds}-seed mean)")
        ax.axvline(0.95, color="0.6", ls=":", lw=1)
        ax.set_xlabel("out-of-sample joint reliability")
        ax.set_ylabel("applied cost over the run ($)")
        ax.set_title(f"{case}-bus")
        ax.legend(fontsize=7)
    declutter(fig, labels)
    return fig


#: Offsets (points) tried in turn for a point label: rings of growing distance.
_OFFSETS = [(dx, dy) for ring in (1, 2, 3, 4) for dx, dy in
            ((2, 2 + 8 * (ring - 1)), (2, -8 * ring), (-14 * ring, 2), (-14 * ring, -8),
             (2 + 12 * ring, -3), (-14 * ring, 2 + 8 * ring), (-14 * ring, -8 * ring),
             (2 + 12 * ring, 2 + 8 * ring), (2 + 12 * ring, -8 * ring))]


def declutter(fig: Any, labels: Sequence[Any]) -> None:
    """Move each point label to the nearest offset where it overlaps no label placed
    before it (in the figure's drawn layout); failing that, the one with fewest overlaps."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not labels:
        return
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    placed: list[Any] = []
    for label in labels:
        best, best_hits = _OFFSETS[0], None
        for offset in _OFFSETS:
            label.xyann = offset
            box = label.get_window_extent(renderer)
            hits = sum(box.overlaps(other) for other in placed)
            if best_hits is None or hits < best_hits:
                best, best_hits = offset, hits
            if hits == 0:
                break
        label.xyann = best
        placed.append(label.get_window_extent(renderer))
