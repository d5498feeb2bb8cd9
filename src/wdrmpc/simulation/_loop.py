"""The receding-horizon loop (Algorithm 1): stage 1 once, then stage 2 per period."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.config import (
    Formulation,
    Method,
    Reformulation,
    ScenarioConfig,
    Target,
    VoltageRows,
)
from wdrmpc.mpc import (
    DRTerms,
    PeriodResult,
    PeriodStatus,
    PerSampleDR,
    Stage2Model,
    Stage2Spec,
    build_projected_dr,
    cost_parts,
    voltage_rows,
)
from wdrmpc.simulation._checkpoint import load_basis, load_periods, save_periods
from wdrmpc.simulation._phase import (
    check_single_phase,
    feedback_voltage_shift,
    is_phase_network,
    phase_view,
)
from wdrmpc.tube import Stage1Result, TightenedSets

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.network import Network

__all__ = [
    "TUBE_METHOD",
    "ClosedLoop",
    "Prepared",
    "assemble",
    "prepare",
    "run_periods",
    "build_dr",
    "build_spec",
    "closed_loop",
    "curtailable_pv",
    "degradation_cost_per_mwh",
    "feedback_margins",
    "run_stage1",
    "select_voltage_rows",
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
    #: the period a resumed run started solving at (0: not resumed)
    resumed_from: int = 0
    #: how the finished periods came back: "restored" (with the basis) or "re-solved"
    resume_mode: str = ""

    @property
    def online_s(self) -> np.ndarray:
        """Build update + solve time per period (s)."""
        return np.array([p.online_s for p in self.periods])

    def applied_cost(self) -> dict[str, float]:
        """Cost of the applied first steps over the run, by part ($)."""
        spec = self.spec
        n = self.pg.shape[0]
        parts = cost_parts(spec, self.pg, self.p0, self.pb, np.abs(self.pb),
                           spec.price_per_mwh[:n])
        parts["total"] = float(sum(parts.values()))
        return parts


def build_spec(
    config: ScenarioConfig, network: Network, data: ScenarioData, sets: TightenedSets
) -> Stage2Spec:
    """Assemble the stage-2 data from the scenario, the network, the data and the tube sets.

    A config with ``data.pv_units = "simbench"`` is expanded here as the data were
    (:func:`wdrmpc.data.expand_pv_units`), so its PV units match the data's columns.
    """
    from wdrmpc.data import expand_pv_units
    from wdrmpc.errors import ConfigError

    config = expand_pv_units(config)
    if is_phase_network(network):  # a three-phase feeder: LinDist3Flow (simulation._phase)
        import dataclasses

        view: Any = phase_view(network, config)  # reads as a Network here
        return dataclasses.replace(build_spec(config, view, data, sets), phases=view.phases,
                                   v0_pu=float(network.v0[0]))  # the feeder's source
    check_single_phase(config, network)
    n_pv = np.shape(data.pv_forecast_mw)[1]
    if len(config.pv) != n_pv:
        raise ConfigError(f"the config has {len(config.pv)} PV units but the scenario data "
                          f"{n_pv}: build the data from this config (wdrmpc.data.from_config)")
    net = network
    gens = config.generators
    grid = config.grid
    node = net.node_indices
    cut = curtailable_pv(config)
    forecast = np.asarray(data.pv_forecast_mw, dtype=float)
    n_slots = forecast.shape[0]
    dg = len(gens)
    per_slot: dict[str, Any] = {}
    if cut.size:  # the curtailment units' limits follow the forecast: [-forecast(t), 0]
        per_slot["gen_p_min_slot_mw"] = np.hstack([
            np.broadcast_to([g.p_min_mw for g in gens], (n_slots, dg)), -forecast[:, cut]])
        per_slot["gen_p_max_slot_mw"] = np.hstack([
            np.broadcast_to([g.p_max_mw for g in gens], (n_slots, dg)),
            np.zeros((n_slots, cut.size))])
    cut_units = [config.pv[i] for i in cut]
    zeros = [0.0] * cut.size
    return Stage2Spec(
        parent=np.asarray(net.parent),
        r_pu=np.asarray(net.r),
        x_pu=np.asarray(net.x),
        base_mva=float(net.base_mva),
        v0_pu=grid.v0_pu,
        v_min_pu=grid.v_min_pu,
        v_max_pu=grid.v_max_pu,
        p_load_mw=np.asarray(net.p_load) * grid.load_scale,
        q_load_mvar=np.asarray(net.q_load) * grid.load_scale,
        gen_nodes=np.asarray(node([g.bus for g in gens] + [p.bus for p in cut_units]),
                             dtype=np.int64),
        gen_p_min_mw=np.array([g.p_min_mw for g in gens] + [-p.rating_mw for p in cut_units]),
        gen_p_max_mw=np.array([g.p_max_mw for g in gens] + zeros),
        gen_q_min_mvar=np.array([g.q_min_mvar for g in gens] + zeros),
        gen_q_max_mvar=np.array([g.q_max_mvar for g in gens] + zeros),
        gen_cost_per_mwh=np.array([g.cost_per_mwh for g in gens]
                                  + [-p.curtailment_cost_per_mwh for p in cut_units]),
        curtail_pv=cut,
        **per_slot,
        substation_in_rule=grid.substation_in_decision_rule,
        substation_cost_per_mwh=grid.substation_cost_per_mwh,
        substation_p_min_mw=grid.substation_p_min_mw,
        substation_p_max_mw=grid.substation_p_max_mw,
        pv_nodes=np.asarray(node([p.bus for p in config.pv]), dtype=np.int64),
        station_nodes=np.asarray(node([s.bus for s in config.stations]), dtype=np.int64),
        degradation_cost_per_mwh=degradation_cost_per_mwh(config),
        dt_h=config.time.dt_h,
        horizon=config.time.horizon,
        demand_multiplier=np.asarray(data.demand_multiplier),
        pv_forecast_mw=np.asarray(data.pv_forecast_mw),
        ev_demand_pred_mw=np.asarray(data.ev_demand_pred_mw),
        price_per_mwh=np.asarray(data.price_per_mwh),
        z_lo=np.asarray(sets.z_lo),
        z_hi=np.asarray(sets.z_hi),
        v_lo=np.asarray(sets.v_lo),
        v_hi=np.asarray(sets.v_hi),
        soft_penalty=config.solver.soft_penalty_per_unit,
        **_sensitivity(net, grid.v0_pu, config),
        v_margin_pu=grid.voltage_margin_pu,
        bus_ids=np.asarray(net.bus_ids),
        **_shunts(net, grid.v0_pu),
    )


def curtailable_pv(config: ScenarioConfig) -> np.ndarray:
    """Indices of the PV units whose curtailment the plan and the decision rule use: the
    ``curtailable`` ones, none with ``grid.pv_curtailment = false``."""
    if not config.grid.pv_curtailment:
        return np.zeros(0, dtype=np.int64)
    return np.array([i for i, p in enumerate(config.pv) if p.curtailable], dtype=np.int64)


def _sensitivity(net: Network, v0: float, config: ScenarioConfig) -> dict[str, Any]:
    """The sensitivity columns of every unit's node (and the root), never ``n x n``."""
    buses = [g.bus for g in config.generators] + [p.bus for p in config.pv] + [
        s.bus for s in config.stations]
    nodes = np.unique(np.concatenate([[0], net.node_indices(buses)])).astype(np.int64)
    m_r, m_x = net.voltage_sensitivity_to(nodes, v0)
    return {"sensitivity_nodes": nodes, "sensitivity_pu_per_mw": m_r,
            "sensitivity_x_pu_per_mvar": m_x}


def _shunts(net: Network, v0: float) -> dict[str, Any]:
    """Constant shunt consumption at v0 for the LP (none for MATPOWER cases)."""
    inj = getattr(net, "shunt_injections", None)
    if inj is None:
        return {}
    p_inj, q_inj = inj(v0)
    if not (np.any(p_inj) or np.any(q_inj)):
        return {}
    return {"shunt_p_mw": -p_inj, "shunt_q_mvar": -q_inj}


def feedback_margins(spec: Stage2Spec, stage1: Stage1Result, *, voltage: bool = False
                     ) -> Stage2Spec:
    """The spec with the substation import (and optionally the voltages) kept clear of the
    battery feedback ``K e`` over the tube.

    Under ``u = v + K e`` each station draws ``K e`` more than planned and the substation
    balances it, so the realised import is ``P_sub + sum_k K_k e_k``. With ``e_k`` in its
    tube ``[a_lo, a_hi]`` the import stays within its limits when
    ``P_min - sum_k min(K a_lo, K a_hi) <= P_sub <= P_max - sum_k max(K a_lo, K a_hi)``,
    per slot. With ``voltage``, the voltage rows also keep the feedback's effect
    ``-M[:, stations] K e`` (the joint target: every family within the run's budget).
    """
    import dataclasses

    n_slots = spec.n_slots
    gain = np.asarray(stage1.gain, dtype=float)
    ka = gain * np.asarray(stage1.lo)[:n_slots]
    kb = gain * np.asarray(stage1.hi)[:n_slots]
    k_min, k_max = np.minimum(ka, kb), np.maximum(ka, kb)  # (H, S)
    changes: dict[str, Any] = {
        "p0_lo_mw": spec.substation_p_min_mw - k_min.sum(axis=1),
        "p0_hi_mw": spec.substation_p_max_mw - k_max.sum(axis=1),
    }
    if voltage and spec.station_nodes.size:
        m_st = spec.sensitivity_to(spec.station_nodes)[1:]  # (L, S), >= 0 on a tree
        up, dn = ((k_min @ m_st.T, k_max @ m_st.T) if spec.phases is None
                  else feedback_voltage_shift(m_st, k_min, k_max))  # three phases: signed
        changes["v_row_hi_pu"] = spec.v_plan_max_pu + up
        changes["v_row_lo_pu"] = spec.v_plan_min_pu + dn
    return dataclasses.replace(spec, **changes)


def run_stage1(config: ScenarioConfig, data: ScenarioData) -> Stage1Result:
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
        data.disturbances_train,
        data.disturbance_model.support(),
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


def select_voltage_rows(config: ScenarioConfig, spec: Stage2Spec, data: ScenarioData,
                        *, bounds_from: Stage2Spec | None = None, margins: bool = True,
                        dominance: bool = True) -> Stage2Spec:
    """The spec with :attr:`~wdrmpc.mpc.Stage2Spec.voltage_rows` set to the rows whose
    limits can bind (:func:`wdrmpc.mpc.voltage_rows`); unchanged under
    ``solver.voltage_rows = "all"``. ``bounds_from`` screens with another spec's bounds
    (the joint planner's widest ones, valid for every allocation it tries);
    ``margins = False`` for an LP without DR margins (the pre-flight check's), and
    ``dominance = False`` keeps every node that can bind."""
    import dataclasses

    if config.solver.voltage_rows is VoltageRows.ALL:
        return spec
    form = config.solver.formulation
    lipschitz = form is Formulation.LIPSCHITZ or (
        form is Formulation.PROJECTED and config.solver.dr_reformulation is Reformulation.LIPSCHITZ)
    if config.method is Method.DETERMINISTIC or not margins:
        cap = "none"
    elif config.risk.target is not Target.INDIVIDUAL:
        cap = "robust"  # rows at levels of their own: keep every row the support can reach
    else:
        cap = "lipschitz" if lipschitz else "exact"
    rows = voltage_rows(
        spec if bounds_from is None else bounds_from, data.pv_error_support,
        samples=np.asarray(data.pv_errors_train), beta=config.risk.beta,
        epsilon=0.0 if config.risk.auto_epsilon else config.risk.radius, cap=cap,
        dominance=dominance,
    )
    return dataclasses.replace(spec, voltage_rows=rows.nodes, voltage_sides=rows.sides)


def build_dr(config: ScenarioConfig, spec: Stage2Spec, data: ScenarioData) -> DRTerms | None:
    """The DR reformulation unit for the configured formulation (None: deterministic, or
    no PV: without static uncertainty every DR-CVaR margin is zero)."""
    if config.method is Method.DETERMINISTIC or spec.pv_nodes.size == 0:
        return None
    rows = spec.row_nodes
    m_rule = spec.sensitivity_to(spec.rule_nodes)[rows]
    m_res = spec.sensitivity_to(spec.pv_nodes)[rows]
    samples = np.asarray(data.pv_errors_train)
    support = data.pv_error_support
    risk = config.risk
    form = config.solver.formulation
    n_gen = spec.n_margin  # every rule participant with limits: DGs, curtailment, substation
    if form is Formulation.PROJECTED:
        return build_projected_dr(
            m_rule=m_rule, m_res=m_res, samples=samples, support=support, beta=risk.beta,
            epsilon=risk.radius, method=config.solver.dr_reformulation, n_gen=n_gen,
            tol=config.solver.projection_tol, sides=spec.voltage_sides,
        )
    return PerSampleDR(
        m_rule=m_rule, m_res=m_res, samples=samples, support=support, beta=risk.beta,
        epsilon=risk.radius, method=form.value, n_gen=n_gen,
    )


def closed_loop(
    config: ScenarioConfig,
    network: Network,
    data: ScenarioData,
    *,
    progress: Callable[[PeriodResult], None] | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    prepared: Prepared | None = None,
) -> ClosedLoop:
    """Run Algorithm 1: stage 1 once, then ``periods`` stage-2 solves.

    Each period applies the first action and advances the nominal SoC
    (``z(t+1) = z(t) + dt v(t)``); the tube is indexed by absolute time
    (FORMULATION section 7, default mode), so the nominal trajectory does not depend
    on the realisation and out-of-sample tests can be evaluated afterwards in batch.

    With ``checkpoint`` (a JSON path), every finished period is saved atomically, and a
    rerun of the same configuration resumes with results identical to an uninterrupted
    run: the per-sample forms restore the finished periods and the solver basis after
    the last one; the projected form and the deterministic reference (milliseconds per
    period, whose solver state is more than a basis) solve the finished periods again.
    ``ClosedLoop.resumed_from`` says where it resumed. ``progress`` is called for every
    period, restored ones included. ``prepared`` supplies stage 1, the spec and a model
    already built (the joint target's planner); otherwise they are built here.
    """
    if prepared is None:
        prepared = prepare(config, network, data)
    stage1, spec, model = prepared.stage1, prepared.spec, prepared.model
    stage1_s, precompute_s, offline_s = (prepared.stage1_s, prepared.precompute_s,
                                         prepared.offline_s)
    ckpt = Path(checkpoint) if checkpoint is not None else None
    restored: list[PeriodResult] = load_periods(ckpt, config) if ckpt is not None else []
    resumed_from = len(restored)
    basis = None
    if restored and model.history_free and ckpt is not None:
        basis = load_basis(ckpt, config, restored[-1].t0)
    if basis is not None:
        # the per-sample forms: each period's solve depends only on its LP and the basis
        # it starts from, so the finished periods are restored and the next one starts
        # from the saved basis, exactly as the uninterrupted run
        model.resume_from(basis)
    else:
        # the incremental forms carry HiGHS's factors and pricing weights from period to
        # period: the finished periods are solved again (milliseconds each) so that the
        # remaining ones see the same solver state as in the uninterrupted run
        restored = []

    def save(results: list[PeriodResult]) -> None:
        if ckpt is not None:
            save_periods(ckpt, config, results,
                         model.basis_state() if model.history_free else None)

    results, soc = run_periods(model, config, restored=restored, progress=progress,
                               on_period=save)
    mode = "" if not resumed_from else "restored" if basis is not None else "re-solved"
    return assemble(config, spec, stage1, results, soc, offline_s=offline_s, stage1_s=stage1_s,
                    precompute_s=precompute_s, build_s=model.build_s,
                    resumed_from=resumed_from, resume_mode=mode)


@dataclass(frozen=True, eq=False)
class Prepared:
    """Stage 1, the stage-2 spec and a (possibly warm) model, with their offline times."""

    stage1: Stage1Result
    spec: Stage2Spec
    model: Stage2Model
    stage1_s: float = 0.0
    precompute_s: float = 0.0
    offline_s: float = 0.0


def prepare(config: ScenarioConfig, network: Network, data: ScenarioData, *,
            stage1: Stage1Result | None = None, spec: Stage2Spec | None = None) -> Prepared:
    """Stage 1, the stage-2 spec (the import kept clear of the battery feedback, the
    voltage rows screened) and its model, as the per-row target plans them.

    ``stage1`` and ``spec`` (unscreened) replace those built here: the joint target's
    planner hands in its tube at a candidate's levels and its spec, and gets the per-row
    rows at the candidate (``solver.joint_rows = "per-candidate"``)."""
    t_off = time.perf_counter()
    if stage1 is None:
        stage1 = run_stage1(config, data)
    stage1_s = time.perf_counter() - t_off
    if spec is None:
        spec = feedback_margins(build_spec(config, network, data, stage1.sets), stage1)
    t_pre = time.perf_counter()
    spec = select_voltage_rows(config, spec, data)
    dr = build_dr(config, spec, data)
    precompute_s = time.perf_counter() - t_pre
    model = Stage2Model(spec, dr, time_limit_s=config.solver.time_limit_s)
    return Prepared(stage1=stage1, spec=spec, model=model, stage1_s=stage1_s,
                    precompute_s=precompute_s, offline_s=time.perf_counter() - t_off)


def run_periods(
    model: Stage2Model,
    config: ScenarioConfig,
    *,
    restored: list[PeriodResult] | None = None,
    progress: Callable[[PeriodResult], None] | None = None,
    on_period: Callable[[list[PeriodResult]], None] | None = None,
    fallback: bool = True,
) -> tuple[list[PeriodResult], np.ndarray]:
    """Solve the periods after ``restored`` on ``model``; the nominal SoC per slot edge.

    ``fallback = False``: a period whose hard problem is infeasible raises
    :class:`~wdrmpc.errors.HardInfeasibleError` instead of solving the soft problem."""
    tl = config.time.periods
    soc = np.zeros((tl + 1, len(config.stations)))
    soc[0] = [s.soc_init_mwh for s in config.stations]
    results = list(restored or [])
    for r in results:
        soc[r.t0 + 1] = r.applied["soc_next"]
        if progress is not None:
            progress(r)
    for t0 in range(len(results), tl):
        res = model.solve(t0, soc[t0], fallback=fallback)
        results.append(res)
        soc[t0 + 1] = res.applied["soc_next"]
        if on_period is not None:
            on_period(results)
        if progress is not None:
            progress(res)
    return results, soc


def assemble(
    config: ScenarioConfig, spec: Stage2Spec, stage1: Stage1Result,
    results: list[PeriodResult], soc: np.ndarray, *, offline_s: float = 0.0,
    stage1_s: float = 0.0, precompute_s: float = 0.0, build_s: float = 0.0,
    resumed_from: int = 0, resume_mode: str = "",
) -> ClosedLoop:
    """Stack the periods' applied actions into a :class:`ClosedLoop`."""
    stack = lambda key: np.array([r.applied[key] for r in results])  # noqa: E731
    v_full = np.array([np.concatenate([[spec.v0_pu], r.plan["v"][0]]) for r in results])
    return ClosedLoop(
        config=config, spec=spec, stage1=stage1, periods=tuple(results),
        pg=stack("pg"), qg=stack("qg"), alpha=stack("alpha"), p0=stack("p0")[:, 0],
        q0=stack("q0")[:, 0], v=v_full, pb=stack("pb"), soc=soc, offline_s=offline_s,
        stage1_s=stage1_s, precompute_s=precompute_s, build_s=build_s,
        resumed_from=resumed_from, resume_mode=resume_mode,
    )


def soft_periods(loop: ClosedLoop) -> list[PeriodResult]:
    """Periods where the hard problem was infeasible and the soft fallback was applied."""
    return [p for p in loop.periods if p.status is PeriodStatus.SOFT]



