"""The run's outputs as files: its trajectories in netCDF (CF conventions).

``trajectories.nc`` holds the applied actions, the nominal states, the plan's voltages
of every bus (or phase) and the forecasts of one closed-loop run
(docs/user-guide.md, "Outputs").
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["trajectories", "write_netcdf"]


def write_netcdf(ds: xr.Dataset, path: Path) -> None:
    """``ds`` as a netCDF-4 file through h5netcdf: what ``ds.to_netcdf(path,
    engine="h5netcdf")`` writes for in-memory data, without its query of the dask
    scheduler (importing dask and distributed, about 0.8 s, for arrays that are never
    chunked), so with an explicit HDF5 lock."""
    from xarray.backends import H5NetCDFStore
    from xarray.backends.locks import HDF5_LOCK

    store = H5NetCDFStore.open(path, mode="w", lock=HDF5_LOCK)
    try:
        ds.dump_to_store(store)
    finally:
        store.close()


#: units and long_name of every variable of ``trajectories.nc`` (CF conventions); the
#: power sign convention: positive = into the feeder (DG, substation, PV) or drawn from
#: it (loads, battery charging)
_VARIABLES: dict[str, tuple[str, str]] = {
    "pg_mw": ("MW", "DG active power output, applied"),
    "pv_curtailment_mw": ("MW", "PV power curtailed below the forecast, applied (0 for a "
                          "unit that is not curtailable)"),
    "qg_mvar": ("MVAr", "DG reactive power output, applied"),
    "alpha": ("1", "share of the total PV forecast error each participant absorbs "
              "(decision rule)"),
    "p_substation_mw": ("MW", "active power imported at the substation, nominal "
                        "(positive into the feeder)"),
    "q_substation_mvar": ("MVAr", "reactive power imported at the substation, nominal"),
    "v_pu": ("1", "voltage magnitude of the plan (LinDistFlow, nominal), per unit"),
    "v_unbalance_pu": ("1", "the voltage_unbalance family's rows (LinDist3Flow, nominal) "
                       "by grid.unbalance: pvur a phase's magnitude less its bus's mean "
                       "(p.u.); lvur a line-to-line magnitude less the bus's mean over "
                       "sqrt(3) v_min; vuf a side of the polygon of |V2| <= u |V1| "
                       "(docs/network.md)"),
    "v_ac_min_pu": ("1", "lowest voltage magnitude over the AC check's realisations "
                    "(AC power flow, losses included), per unit"),
    "v_ac_max_pu": ("1", "highest voltage magnitude over the AC check's realisations "
                    "(AC power flow, losses included), per unit"),
    "pb_mw": ("MW", "battery power of each station, nominal (positive = charging)"),
    "soc_mwh": ("MWh", "battery state of charge, nominal, at the slot edges"),
    "tube_lo_mwh": ("MWh", "lower end of the SoC error tube (offset from the nominal SoC)"),
    "tube_hi_mwh": ("MWh", "upper end of the SoC error tube (offset from the nominal SoC)"),
    "soc_tight_lo_mwh": ("MWh", "tightened lower SoC limit of the nominal SoC, Z(k)"),
    "soc_tight_hi_mwh": ("MWh", "tightened upper SoC limit of the nominal SoC, Z(k)"),
    "pb_tight_lo_mw": ("MW", "tightened lower limit of the nominal battery power, V(k)"),
    "pb_tight_hi_mw": ("MW", "tightened upper limit of the nominal battery power, V(k)"),
    "demand_mw": ("MW", "total active load of the feeder (without EV charging)"),
    "pv_forecast_mw": ("MW", "PV output forecast of each unit"),
    "ev_demand_pred_mw": ("MW", "predicted EV charging demand of each station"),
    "price_per_mwh": ("USD/MWh", "substation energy price"),
}


def _bus_labels(buses: list[int | str]) -> list[int] | list[str]:
    """A coordinate of device buses: the numbers, or all as text where a three-phase
    feeder's device names its bus (netCDF holds one type per coordinate)."""
    if any(isinstance(b, str) for b in buses):
        return [str(b) for b in buses]
    return [int(b) for b in buses]


#: what the ``node`` coordinate holds, per grid model
_NODE_NAMES = {"LinDistFlow": "bus number in the case (the substation first)",
               "LinDist3Flow": "bus.phase as OpenDSS names it (the source first)"}


def trajectories(result: Any) -> Any:
    """The run's trajectories as an xarray Dataset in CF conventions (``trajectories.nc``):
    ``result`` is a :class:`~wdrmpc.RunResult` (its loop, network and AC envelope)."""
    import xarray as xr

    from wdrmpc.simulation import clock_time

    loop = result.loop
    cfg = loop.config
    spec = loop.spec
    tl = loop.pg.shape[0]
    stage1 = loop.stage1
    dt, start = cfg.time.dt_h, cfg.time.start_hour
    # the voltages of buses (or phases), not the readouts that are no voltage of their own
    nodes = spec.voltage_nodes
    names = spec.node_names
    bus = names[nodes]
    unbalance = spec.unbalance_nodes
    station = _bus_labels([s.bus for s in cfg.stations])
    gen = _bus_labels([g.bus for g in cfg.generators])
    dg = spec.n_dg
    curtailed = np.zeros((tl, len(cfg.pv)))
    curtailed[:, spec.curtail_pv] = -loop.pg[:, dg:]
    rule = gen + [f"pv {cfg.pv[i].bus}" for i in spec.curtail_pv] + (
        ["substation"] if cfg.grid.substation_in_decision_rule else [])
    data: dict[str, Any] = {
        "pg_mw": (("time", "generator"), loop.pg[:, :dg]),
        "qg_mvar": (("time", "generator"), loop.qg[:, :dg]),
        "pv_curtailment_mw": (("time", "pv"), curtailed),
        "alpha": (("time", "participant"), loop.alpha),
        "p_substation_mw": (("time",), loop.p0),
        "q_substation_mvar": (("time",), loop.q0),
        "v_pu": (("time", "node"), loop.v[:, nodes]),
        "pb_mw": (("time", "station"), loop.pb),
        "soc_mwh": (("time_edge", "station"), loop.soc),
        "tube_lo_mwh": (("time_edge", "station"), np.asarray(stage1.lo)[: tl + 1]),
        "tube_hi_mwh": (("time_edge", "station"), np.asarray(stage1.hi)[: tl + 1]),
        "soc_tight_lo_mwh": (("time_edge", "station"), spec.soc_lo_mwh[: tl + 1]),
        "soc_tight_hi_mwh": (("time_edge", "station"), spec.soc_hi_mwh[: tl + 1]),
        "pb_tight_lo_mw": (("time", "station"), spec.pb_lo_mw[:tl]),
        "pb_tight_hi_mw": (("time", "station"), spec.pb_hi_mw[:tl]),
        "demand_mw": (("time",), spec.load_p_mw[:tl].sum(axis=1)),
        "pv_forecast_mw": (("time", "pv"), spec.pv_forecast_mw[:tl]),
        "ev_demand_pred_mw": (("time", "station"), spec.ev_demand_pred_mw[:tl]),
        "price_per_mwh": (("time",), spec.price_per_mwh[:tl]),
    }
    coords: dict[str, Any] = {}
    if unbalance.size:
        data["v_unbalance_pu"] = (("time", "unbalance_node"),
                                  spec.unbalance_deviation(loop.v[:, :spec.n_nodes]))
        coords["unbalance_node"] = (
            "unbalance_node", [str(n).replace(".unbalance_", ".") for n in names[unbalance]],
            {"long_name": "bus.phase (pvur), bus.lvur_<line> or bus.vuf_v2_<side> of a "
                          "three-phase bus with an unbalance limit"})
    if result.ac_voltages is not None:
        data["v_ac_min_pu"] = (("time", "node"), np.asarray(result.ac_voltages[0])[:, nodes])
        data["v_ac_max_pu"] = (("time", "node"), np.asarray(result.ac_voltages[1])[:, nodes])
    model = spec.voltage_model
    variables = {**_VARIABLES, "v_pu": ("1", f"voltage magnitude of the plan ({model}, "
                                         "nominal), per unit")}
    data = {k: (dims, vals, dict(zip(("units", "long_name"), variables[k], strict=True)))
            for k, (dims, vals) in data.items()}
    ds = xr.Dataset(
        data,
        coords={
            "time": ("time", np.arange(tl) * dt,
                     {"units": "hours", "long_name": "start of the slot, hours after the "
                      "first period's start (clock: the clock coordinate)"}),
            "time_edge": ("time_edge", np.arange(tl + 1) * dt,
                          {"units": "hours", "long_name": "slot edge, hours after the first "
                           "period's start"}),
            "clock": ("time", [clock_time(k, start, dt) for k in range(tl)],
                      {"long_name": "clock time of day at the start of the slot"}),
            "clock_edge": ("time_edge", [clock_time(k, start, dt) for k in range(tl + 1)],
                           {"long_name": "clock time of day at the slot edge"}),
            "node": ("node", bus, {"long_name": _NODE_NAMES[model]}),
            **coords,
            "station": ("station", station, {"long_name": "bus of the charging station"}),
            "generator": ("generator", gen, {"long_name": "bus of the DG"}),
            "participant": ("participant", [str(r) for r in rule],
                            {"long_name": "bus of the DG (or 'pv <bus>': a PV unit's "
                             "curtailment, or the substation) in the decision rule"}),
            "pv": ("pv", _bus_labels([p.bus for p in cfg.pv]),
                   {"long_name": "bus of the PV unit"}),
        },
        attrs={"Conventions": "CF-1.8",
               "title": f"wdrmpc closed-loop run of {cfg.name} ({cfg.case})",
               "case": cfg.case, "scenario": cfg.name, "method": cfg.method.value,
               "formulation": cfg.solver.formulation.value, "seed": cfg.seed,
               "tube_mode": cfg.solver.tube_mode.value, "start_hour": start,
               "sign_convention": "power positive into the feeder for DGs, PV and the "
                                  "substation; drawn from it for loads and battery "
                                  "charging (pb_mw > 0: charging)"},
    )
    return ds
