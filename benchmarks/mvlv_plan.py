"""A made-up nominal plan on the whole SimBench MV/LV system, for the evaluation benchmarks.

Until stage 2 plans the 5,477-node ``1-MVLV-rural-all-0-sw`` system itself, the evaluation
and the AC check are timed on a plan built here, from real parts:

* the network ``simbench:1-MVLV-rural-all-0-sw`` (5,477 nodes after the bus-bus switches
  merge) and its 2016 profiles (``data.profile_source = "simbench"``, 2016-06-18, hourly,
  ``Tl = 12`` applied periods from 08:00, horizon 12, PV months 5-8: 92 test days);
* every SimBench PV generator (569 buses, ratings = SimBench's ``p_mw`` summed per bus;
  7 distinct profiles), the four biomass/hydro units as DGs, ``n_stations`` (20) charging
  stations on LV load buses drawn at seed 0, the LMI gain and tubes from stage 1
  (:func:`wdrmpc.simulation.run_stage1`) and the stage-2 spec from
  :func:`wdrmpc.simulation.build_spec`;
* a nominal plan that no optimiser chose: DGs at 60 % of their rating, the substation
  (in the decision rule) taking 80 % of the PV error and the DGs 20 % by capacity,
  batteries charging 0.005 MW in the morning and discharging in the
  afternoon, ``v`` and ``p0`` from LinDistFlow of the resulting injections;
* voltage limits that 1 % of realisations cross on each side (the 1 % and 99 % quantiles of
  the realised extremes on 200 draws of their own), a plan at its limits as an optimised
  one is: the benchmark exercises violations, not only the easy all-clear case.
"""

from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

CASE = "simbench:1-MVLV-rural-all-0-sw"


def mvlv_plan(n_stations: int = 20, periods: int = 12, seed: int = 0,
              case: str = CASE) -> dict[str, Any]:
    """Build ``{"loop", "data", "network", "build_s"}`` for the MV/LV system (see module doc)."""
    from wdrmpc.config import config_from_dict
    from wdrmpc.data import from_config
    from wdrmpc.data._simbench import dispatchable_units, simbench_year
    from wdrmpc.network import lindistflow, load_network
    from wdrmpc.simulation import build_spec, run_stage1

    t0 = time.perf_counter()
    net = load_network(case)
    year = simbench_year(case)
    pv_mw: dict[int, float] = {}
    for bus, _typ, prof, p in year.sgen:
        if str(prof).startswith("PV") and p > 0:
            pv_mw[int(bus)] = pv_mw.get(int(bus), 0.0) + float(p)
    gens = dispatchable_units(case)
    load_nodes = np.flatnonzero(np.asarray(net.p_load) > 0)
    lv = load_nodes[np.asarray(net.p_load)[load_nodes] < 0.05]  # household-sized loads
    rng = np.random.default_rng(seed)
    st_nodes = np.sort(rng.choice(lv, size=n_stations, replace=False))
    st_buses = [int(b) for b in np.asarray(net.bus_ids)[st_nodes]]
    cfg = config_from_dict({
        "name": "mvlv-eval-bench",
        "case": case,
        "seed": seed,
        "method": "wdr-mpc",
        "time": {"dt_h": 1.0, "horizon": 12, "periods": periods, "start_hour": 8},
        "grid": {"v_min_pu": 0.9, "v_max_pu": 1.1, "v0_pu": 1.025,
                 "substation_cost_per_mwh": 60.0, "substation_in_decision_rule": True},
        "generators": [{"bus": int(b), "p_max_mw": float(p), "q_min_mvar": -0.1,
                        "q_max_mvar": 0.1, "cost_per_mwh": 30.0 + i}
                       for i, (b, _, p) in enumerate(gens)],
        "pv": [{"bus": b, "rating_mw": r} for b, r in sorted(pv_mw.items())],
        "stations": [{"bus": b, "capacity_mwh": 0.1, "soc_init_mwh": 0.05,
                      "p_charge_max_mw": 0.03, "p_discharge_max_mw": 0.03,
                      "demand_peak_mw": 0.03} for b in st_buses],
        "risk": {"beta": 0.95, "epsilon": 0.001, "target": "individual",
                 "static_samples": 30, "dynamic_samples": 500, "tests": 5000},
        "data": {"profile_source": "simbench", "profile_date": "2016-06-18",
                 "pv_months": [5, 6, 7, 8], "ev_model": "uniform", "ev_radius": 0.2},
        "solver": {"formulation": "projected"},
    })
    data = from_config(cfg, np.random.default_rng(seed))
    stage1 = run_stage1(cfg, data)
    spec = build_spec(cfg, net, data, stage1.sets)
    tl = periods
    n_gen = spec.gen_nodes.size
    pg = np.tile(0.6 * spec.gen_p_max_mw, (tl, 1))
    # the DGs take 20 % of the PV error by capacity, the substation the rest
    share = 0.2 * spec.gen_p_max_mw / spec.gen_p_max_mw.sum()
    alpha = np.tile(np.append(share, 0.8), (tl, 1))
    qg = np.zeros((tl, n_gen))
    hours = np.arange(tl)
    pb = np.where(hours < tl // 2, 0.005, -0.005)[:, None] * np.ones((1, n_stations))
    soc = np.vstack([np.full((1, n_stations), 0.05),
                     0.05 + np.cumsum(pb * spec.dt_h, axis=0)])
    p = -spec.load_p_mw[:tl].copy()
    np.add.at(p.T, spec.gen_nodes, pg.T)
    np.add.at(p.T, spec.pv_nodes, spec.pv_forecast_mw[:tl].T)
    np.subtract.at(p.T, spec.station_nodes, (spec.ev_demand_pred_mw[:tl] + pb).T)
    q = -spec.load_q_mvar[:tl].copy()
    np.add.at(q.T, spec.gen_nodes, qg.T)
    v = lindistflow(net.with_loads(spec.p_load_mw, spec.q_load_mvar), p, q, v0=spec.v0_pu)
    p0 = -p.sum(axis=1)
    loop = SimpleNamespace(config=cfg, spec=spec, stage1=stage1, pg=pg, qg=qg, alpha=alpha,
                           p0=p0, q0=np.zeros(tl), v=v, pb=pb, soc=soc)
    # limits that 1 % of realisations cross on each side (on 200 draws of their own)
    from wdrmpc.evaluation import realise

    draw = np.random.default_rng(seed + 1)
    real = realise(loop, data.disturbance_model.sample(draw, 200),
                   data.sample_pv_errors_test(draw, 200))
    v_hi = float(np.quantile(real.v[:, :, 1:].max(axis=(1, 2)), 0.99))
    v_lo = float(np.quantile(real.v[:, :, 1:].min(axis=(1, 2)), 0.01))
    loop.spec = dataclasses.replace(spec, v_min_pu=v_lo, v_max_pu=v_hi)
    return {"loop": loop, "data": data, "network": net,
            "build_s": time.perf_counter() - t0}
