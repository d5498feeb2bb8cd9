"""The receding-horizon loop (Algorithm 1): stage 1 once, then stage 2 per period."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wdrmpc.config import Formulation, Method, ScenarioConfig
from wdrmpc.mpc import (
    PeriodResult,
    PeriodStatus,
    PerSampleDR,
    Stage2Model,
    Stage2Spec,
    build_projected_dr,
)
from wdrmpc.simulation._checkpoint import load_periods, save_periods
from wdrmpc.tube import Stage1Result

__all__ = [
    "TUBE_METHOD",
    "ClosedLoop",
    "build_dr",
    "build_spec",
    "closed_loop",
    "degradation_cost_per_mwh",
    "run_stage1",
    "soft_periods",
]

#: How each closed-loop method builds its SoC tube (FORMULATION section 5).
TUBE_METHOD = {
    Method.WDR_MPC: "wdr",
    Method.SAA_MPC: "saa",
    Method.NORMAL_MPC: "none",
    Method.STATIC: "static",
    Method.DETERMINISTIC: "none",
}


def degradation_cost_per_mwh(config: ScenarioConfig) -> np.ndarray:
    """Battery degradation cost per MWh of throughput, per station.

    ``c_k = C^B_k T_k / (1 - eta_end)`` with ``T_k = B1 exp(B2 I_c) sum |P^B| dt``
    (Antoniadou-Plytaria et al. 2020), so each MWh of throughput costs
    ``C^B_k B1 exp(B2 I_c) / (1 - eta_end)`` where ``C^B_k`` is the installation cost
    ($/kWh x capacity in kWh).
    """
    deg = config.degradation
    rate = deg.b1 * np.exp(deg.b2 * deg.i_c)
    return np.array([
        st.battery_cost_per_kwh * st.capacity_mwh * 1e3 * rate / (1.0 - st.eta_end)
        for st in config.stations
    ])


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Applied actions and nominal states of a closed-loop run, plus its timings.

    Arrays are indexed by period ``t = 0..Tl-1`` (``soc`` by ``t = 0..Tl``: nominal SoC
    at the start of each slot and after the last one).
    """

    config: ScenarioConfig
    spec: Stage2Spec
    stage1: Stage1Result
    periods: tuple[PeriodResult, ...]
    pg: np.ndarray
    qg: np.ndarray
    alpha: np.ndarray
    p0: np.ndarray
    q0: np.ndarray
    v: np.ndarray
    pb: np.ndarray
    soc: np.ndarray
    offline_s: float
    stage1_s: float
    precompute_s: float
    build_s: float

    @property
    def online_s(self) -> np.ndarray:
        """Build update + solve time per period (s)."""
        return np.array([p.online_s for p in self.periods])

    def applied_cost(self) -> dict[str, float]:
        """Cost of the applied first steps over the run, by part ($)."""
        spec = self.spec
        dt = spec.dt_h
        n = self.pg.shape[0]
        price = spec.price_per_mwh[:n]
        parts = {
            "generation": float(np.sum(self.pg @ spec.gen_cost_per_mwh) * dt),
            "substation": float(np.sum(self.p0) * spec.substation_cost_per_mwh * dt),
            "charging": float(np.sum(price[:, None] * self.pb) * dt),
            "degradation": float(np.sum(np.abs(self.pb) @ spec.degradation_cost_per_mwh) * dt),
        }
        parts["total"] = float(sum(parts.values()))
        return parts


def build_spec(config: ScenarioConfig, network: object, data: object, sets: object) -> Stage2Spec:
    """Assemble the stage-2 data from the scenario, the network, the data and the tube sets."""
    net = network
    gens = config.generators
    grid = config.grid
    node = net.node_indices  # type: ignore[attr-defined]
    return Stage2Spec(
        parent=np.asarray(net.parent),  # type: ignore[attr-defined]
        r_pu=np.asarray(net.r),  # type: ignore[attr-defined]
        x_pu=np.asarray(net.x),  # type: ignore[attr-defined]
        base_mva=float(net.base_mva),  # type: ignore[attr-defined]
        v0_pu=grid.v0_pu,
        v_min_pu=grid.v_min_pu,
        v_max_pu=grid.v_max_pu,
        p_load_mw=np.asarray(net.p_load) * grid.load_scale,  # type: ignore[attr-defined]
        q_load_mvar=np.asarray(net.q_load) * grid.load_scale,  # type: ignore[attr-defined]
        gen_nodes=np.asarray(node([g.bus for g in gens]), dtype=np.int64),
        gen_p_min_mw=np.array([g.p_min_mw for g in gens]),
        gen_p_max_mw=np.array([g.p_max_mw for g in gens]),
        gen_q_min_mvar=np.array([g.q_min_mvar for g in gens]),
        gen_q_max_mvar=np.array([g.q_max_mvar for g in gens]),
        gen_cost_per_mwh=np.array([g.cost_per_mwh for g in gens]),
        substation_in_rule=grid.substation_in_decision_rule,
        substation_cost_per_mwh=grid.substation_cost_per_mwh,
        substation_p_min_mw=grid.substation_p_min_mw,
        substation_p_max_mw=grid.substation_p_max_mw,
        pv_nodes=np.asarray(node([p.bus for p in config.pv]), dtype=np.int64),
        station_nodes=np.asarray(node([s.bus for s in config.stations]), dtype=np.int64),
        degradation_cost_per_mwh=degradation_cost_per_mwh(config),
        dt_h=config.time.dt_h,
        horizon=config.time.horizon,
        demand_multiplier=np.asarray(data.demand_multiplier),  # type: ignore[attr-defined]
        pv_forecast_mw=np.asarray(data.pv_forecast_mw),  # type: ignore[attr-defined]
        ev_demand_pred_mw=np.asarray(data.ev_demand_pred_mw),  # type: ignore[attr-defined]
        price_per_mwh=np.asarray(data.price_per_mwh),  # type: ignore[attr-defined]
        z_lo=np.asarray(sets.z_lo),  # type: ignore[attr-defined]
        z_hi=np.asarray(sets.z_hi),  # type: ignore[attr-defined]
        v_lo=np.asarray(sets.v_lo),  # type: ignore[attr-defined]
        v_hi=np.asarray(sets.v_hi),  # type: ignore[attr-defined]
        soft_penalty=config.solver.soft_penalty_per_unit,
        sensitivity_pu_per_mw=net.voltage_sensitivity(grid.v0_pu)[0],  # type: ignore[attr-defined]
        v_margin_pu=grid.voltage_margin_pu,
        bus_ids=np.asarray(net.bus_ids),  # type: ignore[attr-defined]
        **_shunts(net, grid.v0_pu),
    )


def _shunts(net: object, v0: float) -> dict[str, np.ndarray]:
    """Constant shunt consumption at v0 for the LP (none for MATPOWER cases)."""
    inj = getattr(net, "shunt_injections", None)
    if inj is None:
        return {}
    p_inj, q_inj = inj(v0)
    if not (np.any(p_inj) or np.any(q_inj)):
        return {}
    return {"shunt_p_mw": -p_inj, "shunt_q_mvar": -q_inj}


def run_stage1(config: ScenarioConfig, data: object) -> Stage1Result:
    """Stage 1 for the configured method: gain, tube bounds and tightened sets."""
    from wdrmpc.tube import compute_stage1

    st = config.stations
    # stations without a configured gain get the LMI design (NaN: compute_stage1 designs
    # each with its own disturbance bound)
    gains = [s.gain for s in st]
    gain = None if all(g is None for g in gains) else np.array(
        [np.nan if g is None else g for g in gains]
    )
    static = config.method is Method.STATIC
    result = compute_stage1(
        data.disturbances_train,  # type: ignore[attr-defined]
        data.disturbance_model.support(),  # type: ignore[attr-defined]
        dt_h=config.time.dt_h,
        beta=config.risk.beta,
        epsilon=config.risk.epsilon_tube,
        method=TUBE_METHOD[config.method],
        reformulation=config.solver.tube_reformulation,
        soc_min=[s.soc_min_mwh for s in st],
        soc_max=[s.capacity_mwh for s in st],
        p_ch_max=[s.p_charge_max_mw for s in st],
        p_dch_max=[s.p_discharge_max_mw for s in st],
        gain=None if static else gain,
        station_names=[f"station at bus {s.bus}" for s in st],
        # The Static method (Guo et al. 2018) treats the charging-demand error as a
        # per-hour static uncertainty (a flexible load): no SoC feedback (K = 0), so the
        # power set is not tightened and the SoC set only by the one-step bound, while
        # physics still accumulates the error (a_cl = 1).
        feedback=not static,
    )
    return result


def build_dr(config: ScenarioConfig, spec: Stage2Spec, data: object) -> object | None:
    """The DR reformulation unit for the configured formulation (None: deterministic)."""
    if config.method is Method.DETERMINISTIC:
        return None
    m = spec.sensitivity()
    m_rule = m[1:][:, spec.rule_nodes]
    m_res = m[1:][:, spec.pv_nodes]
    samples = np.asarray(data.pv_errors_train)  # type: ignore[attr-defined]
    support = data.pv_error_support  # type: ignore[attr-defined]
    risk = config.risk
    form = config.solver.formulation
    n_gen = spec.gen_nodes.size
    if form is Formulation.PROJECTED:
        return build_projected_dr(
            m_rule=m_rule, m_res=m_res, samples=samples, support=support, beta=risk.beta,
            epsilon=risk.epsilon, method=config.solver.dr_reformulation, n_gen=n_gen,
            tol=config.solver.projection_tol,
        )
    return PerSampleDR(
        m_rule=m_rule, m_res=m_res, samples=samples, support=support, beta=risk.beta,
        epsilon=risk.epsilon, method=form.value, n_gen=n_gen,
    )


def closed_loop(
    config: ScenarioConfig,
    network: object,
    data: object,
    *,
    progress: Callable[[PeriodResult], None] | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
) -> ClosedLoop:
    """Run Algorithm 1: stage 1 once, then ``periods`` stage-2 solves.

    Each period applies the first action and advances the nominal SoC
    (``z(t+1) = z(t) + dt v(t)``); the tube is indexed by absolute time
    (FORMULATION section 7, default mode), so the nominal trajectory does not depend
    on the realisation and out-of-sample tests can be evaluated afterwards in batch.

    With ``checkpoint`` (a JSON path), every finished period is saved atomically and a
    rerun of the same configuration restores the finished periods and solves only the
    rest (the first resumed period is solved cold). ``progress`` is called for every
    period, restored ones included.
    """
    t_off = time.perf_counter()
    stage1 = run_stage1(config, data)
    stage1_s = time.perf_counter() - t_off
    spec = build_spec(config, network, data, stage1.sets)
    t_pre = time.perf_counter()
    dr = build_dr(config, spec, data)
    precompute_s = time.perf_counter() - t_pre
    model = Stage2Model(spec, dr, time_limit_s=config.solver.time_limit_s)  # type: ignore[arg-type]
    offline_s = time.perf_counter() - t_off
    tl = config.time.periods
    soc = np.zeros((tl + 1, spec.station_nodes.size))
    soc[0] = [s.soc_init_mwh for s in config.stations]
    ckpt = Path(checkpoint) if checkpoint is not None else None
    results: list[PeriodResult] = load_periods(ckpt, config) if ckpt is not None else []
    for r in results:
        soc[r.t0 + 1] = r.applied["soc_next"]
        if progress is not None:
            progress(r)
    for t0 in range(len(results), tl):
        res = model.solve(t0, soc[t0])
        results.append(res)
        soc[t0 + 1] = res.applied["soc_next"]
        if ckpt is not None:
            save_periods(ckpt, config, results)
        if progress is not None:
            progress(res)
    stack = lambda key: np.array([r.applied[key] for r in results])  # noqa: E731
    v_full = np.array([np.concatenate([[spec.v0_pu], r.plan["v"][0]]) for r in results])
    return ClosedLoop(
        config=config, spec=spec, stage1=stage1, periods=tuple(results),
        pg=stack("pg"), qg=stack("qg"), alpha=stack("alpha"), p0=stack("p0")[:, 0],
        q0=stack("q0")[:, 0], v=v_full, pb=stack("pb"), soc=soc, offline_s=offline_s,
        stage1_s=stage1_s, precompute_s=precompute_s, build_s=model.build_s,
    )


def soft_periods(loop: ClosedLoop) -> list[PeriodResult]:
    """Periods where the hard problem was infeasible and the soft fallback was applied."""
    return [p for p in loop.periods if p.status is PeriodStatus.SOFT]



