"""Figures of a closed-loop run (matplotlib ``Figure`` objects, no pyplot state).

Every figure of a run is drawn over clock time of day, with powers as steps (a slot's
value holds over the slot), its title naming the scenario, the method, the reliability
target, beta and the radius used, and its legend beside the axes, not over the data.
Sign convention: a power is positive into the feeder for DGs, PV and the substation
import, and drawn from it for loads and battery charging (battery power > 0: charging).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wdrmpc import families

__all__ = [
    "figure_grid", "plot_charging_power", "plot_generators", "plot_power", "plot_soc",
    "plot_thermal", "plot_violations", "plot_voltage", "power_panel", "run_title", "soc_panel",
    "time_axis",
]

_LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 7,
           "borderaxespad": 0.0}


def figure_grid(n_rows: int, n_cols: int = 1, height: float = 2.8, width: float = 8.0) -> Any:
    """A constrained-layout figure and its (n_rows, n_cols) array of axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height * n_rows), layout="constrained")
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    return fig, axes


def run_title(result: Any, what: str) -> str:
    """``what`` with the scenario, method, target, beta and the radius used."""
    cfg = result.loop.config
    risk = result.summary.risk
    eps = risk.epsilon_used
    radius = f"radius {eps:.3g} MW" if isinstance(eps, (int, float)) else "radius -"
    from pathlib import Path

    case = Path(cfg.case).name if Path(cfg.case).suffix else cfg.case
    name = cfg.name if cfg.name == case else f"{cfg.name} ({case})"
    return (f"{name}: {what}\n{cfg.method.value}, {risk.target} target, "
            f"beta = {risk.beta:g}, {radius}")


def soc_panel(ax: Any, ds: Any, i: int, soc_min: float, soc_max: float) -> None:
    """Station ``i`` of trajectories ``ds``: nominal SoC, its tube, Z(k) and the limits."""
    t = ds["time_edge"].values
    z = ds["soc_mwh"].values[:, i]
    ax.fill_between(t, z + ds["tube_lo_mwh"].values[:, i], z + ds["tube_hi_mwh"].values[:, i],
                    alpha=0.3, label="nominal + tube")
    ax.plot(t, z, "k-", label="nominal SoC z")
    ax.step(t, ds["soc_tight_lo_mwh"].values[:, i], "g--", where="mid",
            label="tightened set Z(k)")
    ax.step(t, ds["soc_tight_hi_mwh"].values[:, i], "g--", where="mid")
    ax.axhline(soc_min, color="r", lw=0.8, label="SoC limits")
    ax.axhline(soc_max, color="r", lw=0.8)
    ax.set_ylabel("SoC (MWh)")


def _held(values: Any) -> Any:
    """A per-slot series with its last value repeated: drawn over ``time_edge`` with
    ``where="post"``, the last slot's step is drawn to its end like the others."""
    v = np.asarray(values)
    return np.append(v, v[-1:], axis=0)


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
    ax.step(t, _held(ds["pb_mw"].values[:, i]), "k-", where="post",
            label="nominal battery power")
    ax.step(t, _held(ds["pb_tight_lo_mw"].values[:, i]), "g--", where="post",
            label="tightened set V(k)")
    ax.step(t, _held(ds["pb_tight_hi_mw"].values[:, i]), "g--", where="post")
    ax.axhline(p_min, color="r", lw=0.8, label="power limits")
    ax.axhline(p_max, color="r", lw=0.8)
    ax.set_ylabel("battery power (MW)\n+ charging, - discharging")


def plot_soc(result: Any) -> Any:
    """Nominal SoC, the tube around it, the tightened set Z(k) and the physical limits."""
    ds = result.trajectories
    cfg = result.loop.config
    fig, axes = figure_grid(len(cfg.stations))
    for i, (ax, st) in enumerate(zip(axes[:, 0], cfg.stations, strict=True)):
        soc_panel(ax, ds, i, st.soc_min_mwh, st.capacity_mwh)
        ax.set_title(f"station at bus {st.bus}", fontsize=9)
        time_axis(ax, ds)
    axes[0, 0].legend(**_LEGEND)
    fig.suptitle(run_title(result, "state of charge"), fontsize=10)
    return fig


def plot_charging_power(result: Any) -> Any:
    """Nominal battery power with the tightened set V(k) and the physical limits."""
    ds = result.trajectories
    cfg = result.loop.config
    fig, axes = figure_grid(len(cfg.stations))
    for i, (ax, st) in enumerate(zip(axes[:, 0], cfg.stations, strict=True)):
        power_panel(ax, ds, i, -st.p_discharge_max_mw, st.p_charge_max_mw)
        ax.set_title(f"station at bus {st.bus}", fontsize=9)
        time_axis(ax, ds)
    axes[0, 0].legend(**_LEGEND)
    fig.suptitle(run_title(result, "battery power"), fontsize=10)
    return fig


def plot_power(result: Any) -> Any:
    """Demand, DG generation, substation import, PV forecast and charging demand."""
    ds = result.trajectories
    fig, axes = figure_grid(1, height=3.8)
    ax = axes[0, 0]
    t = ds["time_edge"].values
    series = [
        ("demand (without EVs)", ds["demand_mw"].values),
        ("DG generation", ds["pg_mw"].values.sum(axis=1)),
        ("substation import", ds["p_substation_mw"].values),
        ("PV forecast", ds["pv_forecast_mw"].values.sum(axis=1)),
        ("charging stations (grid side)",
         ds["ev_demand_pred_mw"].values.sum(axis=1) + ds["pb_mw"].values.sum(axis=1)),
    ]
    for label, values in series:
        ax.step(t, _held(values), where="post", label=label)
    ax.axhline(0, color="k", lw=0.5)
    time_axis(ax, ds)
    ax.set_ylabel("MW\n+ into the feeder (DG, PV, import)\n+ drawn (demand, stations)",
                  fontsize=8)
    ax.legend(**_LEGEND)
    fig.suptitle(run_title(result, "demand, generation and PV"), fontsize=10)
    return fig


def _limit_lines(ax: Any, lo: float, hi: float, values: Any) -> str:
    """Draw the limits that lie near the data; name the ones off the scale."""
    span = float(np.ptp(values)) if np.size(values) else 0.0
    near = max(1.0, 5.0 * span + float(np.max(np.abs(values), initial=0.0)))
    off = []
    for value, name in ((lo, "min"), (hi, "max")):
        if abs(value) <= near:
            ax.axhline(value, color="r", lw=0.8)
        else:
            off.append(f"{name} {value:g} MW")
    return f" (limits off the scale: {', '.join(off)})" if off else ""


def plot_generators(result: Any) -> Any:
    """Each DG's output against its limits, and the substation import against its own."""
    ds = result.trajectories
    cfg = result.loop.config
    spec = result.loop.spec
    t = ds["time_edge"].values
    n = len(cfg.generators)
    fig, axes = figure_grid(n + 1, height=2.2)
    for i, (ax, g) in enumerate(zip(axes[:n, 0], cfg.generators, strict=True)):
        pg = ds["pg_mw"].values[:, i]
        ax.step(t, _held(pg), "b-", where="post", label="output (applied, nominal)")
        ax.axhline(g.p_min_mw, color="r", lw=0.8, label="limits")
        ax.axhline(g.p_max_mw, color="r", lw=0.8)
        ax.set_ylabel("MW")
        ax.set_title(f"DG at bus {g.bus}: {g.p_min_mw:g}-{g.p_max_mw:g} MW", fontsize=9)
        time_axis(ax, ds)
    ax = axes[n, 0]
    p0 = ds["p_substation_mw"].values
    ax.step(t, _held(p0), "c-", where="post", label="substation import (nominal)")
    note = _limit_lines(ax, float(spec.substation_p_min_mw), float(spec.substation_p_max_mw),
                        p0)
    ax.set_ylabel("MW")
    ax.set_title(f"substation import, + into the feeder{note}", fontsize=9)
    time_axis(ax, ds)
    axes[0, 0].legend(**_LEGEND)
    axes[n, 0].legend(**_LEGEND)
    fig.suptitle(run_title(result, "DG output and substation import against their limits"),
                 fontsize=10)
    return fig


def plot_voltage(result: Any) -> Any:
    """Voltage magnitudes along the feeder and over the day, with the limits, the plan's
    (LinDistFlow) and, where the AC check ran, the AC power flow's range."""
    ds = result.trajectories
    spec = result.loop.spec
    v = ds["v_pu"].values  # (Tl, nodes): the voltages of buses or phases (spec.voltage_nodes)
    ac = "v_ac_min_pu" in ds
    fig, axes = figure_grid(2, height=3.2)
    ax = axes[0, 0]
    dist = spec.grid.path_resistance_ohm()[spec.voltage_nodes]
    order = np.argsort(dist, kind="stable")
    d = dist[order]
    ax.plot(d, v.min(axis=0)[order], "b.", ms=4, label="plan, lowest over the day")
    ax.plot(d, v.max(axis=0)[order], "b+", ms=4, label="plan, highest over the day")
    if ac:
        ax.plot(d, np.nanmin(ds["v_ac_min_pu"].values, axis=0)[order], "mv", ms=3,
                label="AC check, lowest")
        ax.plot(d, np.nanmax(ds["v_ac_max_pu"].values, axis=0)[order], "m^", ms=3,
                label="AC check, highest")
    _voltage_limits(ax, spec)
    ax.set_xlabel("resistance of the path to the substation (ohm)")
    ax.set_ylabel("voltage (p.u.)")
    ax.set_title("along the feeder: every bus", fontsize=9)
    ax.legend(**_LEGEND)
    ax = axes[1, 0]
    t = ds["time_edge"].values
    ax.step(t, _held(np.nanmin(v[:, 1:], axis=1)), "b-", where="post", label="plan, lowest bus")
    ax.step(t, _held(np.nanmax(v[:, 1:], axis=1)), "b--", where="post",
            label="plan, highest bus")
    if ac:
        ax.step(t, _held(np.nanmin(ds["v_ac_min_pu"].values[:, 1:], axis=1)), "m-",
                where="post", label="AC check, lowest")
        ax.step(t, _held(np.nanmax(ds["v_ac_max_pu"].values[:, 1:], axis=1)), "m--",
                where="post", label="AC check, highest")
    _voltage_limits(ax, spec)
    time_axis(ax, ds)
    ax.set_ylabel("voltage (p.u.)")
    ax.set_title("over the day: the lowest and highest bus of each hour", fontsize=9)
    ax.legend(**_LEGEND)
    fig.suptitle(run_title(result, "voltage magnitudes"), fontsize=10)
    return fig


def _voltage_limits(ax: Any, spec: Any) -> None:
    ax.axhline(float(spec.v_min_pu), color="r", lw=0.8, label="limits")
    ax.axhline(float(spec.v_max_pu), color="r", lw=0.8)
    if float(spec.v_plan_min_pu) > float(spec.v_min_pu):
        ax.axhline(float(spec.v_plan_min_pu), color="r", lw=0.6, ls=":",
                   label="limits less the AC-loss margin")
        ax.axhline(float(spec.v_plan_max_pu), color="r", lw=0.6, ls=":")


def plot_violations(result: Any) -> Any:
    """Share of the out-of-sample realisations that violate each family of limits in each
    hour (the SoC at the hour's end), and any limit (``joint``)."""
    rel = result.reliability
    ds = result.trajectories
    per_slot = rel.per_slot or {}
    fig, axes = figure_grid(1, height=3.4)
    ax = axes[0, 0]
    t = ds["time"].values
    dt = float(t[1] - t[0]) if t.size > 1 else float(result.loop.config.time.dt_h)
    fams = [f for f in families.REGISTRY if f.name in per_slot]
    width = 0.8 * dt / max(len(fams), 1)
    for i, f in enumerate(fams):
        ax.bar(t + (i + 0.5) * width + 0.1 * dt, 100 * np.asarray(per_slot[f.name]), width,
               align="center", label=f.label)
    if "joint" in per_slot:
        ax.step(ds["time_edge"].values, _held(100 * np.asarray(per_slot["joint"])), "k-",
                where="post", label="any limit (joint)")
    time_axis(ax, ds)
    ax.set_ylabel("realisations violating (%)")
    ax.set_ylim(bottom=0)
    ax.set_title(f"out of sample: {rel.n_tests} x {rel.n_rounds} realisations", fontsize=9)
    ax.legend(**_LEGEND)
    fig.suptitle(run_title(result, "violations per hour"), fontsize=10)
    return fig


def plot_thermal(result: Any, n_branches: int = 6) -> Any:
    """The most loaded rated branches over the day: the plan's apparent power
    ``sqrt(P^2 + Q^2)`` (LinDistFlow; on a three-phase feeder LinDist3Flow's, per branch
    phase against its ``V_min I_max``) as a share of each branch's rating, with the rating
    and the inscribed octagon's inner radius the plan keeps in the worst direction
    (``thermal`` family; a grid without ratings has no such figure)."""
    spec = result.loop.spec
    fam = families.THERMAL
    ro = fam.readout_of(spec)
    if ro is None or fam.measure is None:
        raise ValueError("the run's grid has no rated branch: no thermal figure")
    ds = result.trajectories
    tl = int(np.asarray(result.loop.pg).shape[0])
    rows = np.asarray(result.loop.v, dtype=float)[:tl, ro.nodes].T  # (E, Tl)
    loading = 100.0 * (fam.measure(ro, rows) / ro.limit[:, None] + 1.0)  # (M, Tl) %
    top = np.argsort(-loading.max(axis=1), kind="stable")[:n_branches]
    fig, axes = figure_grid(1, height=3.6)
    ax = axes[0, 0]
    t = ds["time_edge"].values
    # a phase grid's rows name their phase ("phase a of the branch to bus")
    first = np.unique(np.asarray(ro.element), return_index=True)[1]
    per_phase = bool(ro.rows.words)
    for e in top:
        bus = spec.bus_label(int(ro.element_node[e]))
        what = ro.rows.words[int(first[e])] if per_phase else fam.element
        ax.step(t, _held(loading[e]), where="post",
                label=f"{what} {bus} ({ro.limit[e]:.3g} MVA{' per phase' * per_phase})")
    ax.axhline(100.0, color="r", lw=0.8, label="rating")
    ax.axhline(100.0 * (1.0 - families.POLYGON_GAP), color="r", lw=0.6, ls=":",
               label=f"octagon's inner radius ({100 * (1 - families.POLYGON_GAP):.1f} %)")
    time_axis(ax, ds)
    ax.set_ylabel("plan's apparent power (% of rating)")
    ax.set_ylim(bottom=0)
    branches = "branch phases" if per_phase else "branches"
    ax.set_title(f"the {top.size} most loaded of {ro.limit.size} rated {branches} "
                 f"({spec.grid.name}, lossless)", fontsize=9)
    ax.legend(**_LEGEND)
    fig.suptitle(run_title(result, "branch loading"), fontsize=10)
    return fig
