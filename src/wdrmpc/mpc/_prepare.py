"""The one problem builder: a scenario's stage 1, stage-2 spec and model.

:func:`prepare` turns a config, a network and scenario data into a :class:`Prepared`
(stage 1's tube, the stage-2 spec and its persistent model) in the order the algorithm
needs them:

1. :func:`run_stage1`: the SoC feedback gain, the tube and the tightened sets;
2. :func:`build_spec`: the stage-2 data (the units, the network's sensitivities, the
   profiles, the tightened sets), on a three-phase feeder through :func:`phase_view`;
3. :func:`feedback_margins`: the substation import (and under the joint target the
   voltages) kept clear of the battery feedback over the tube;
4. :func:`select_voltage_rows`: the voltage rows whose limits can bind;
5. :func:`build_dr`: the DR-CVaR reformulation of the configured form;
6. :class:`~wdrmpc.mpc.Stage2Model`: the LP, built once and updated each period.

The per-row closed loop (:func:`wdrmpc.simulation.closed_loop`), the joint target's
planner (:mod:`wdrmpc.joint`) and the pre-flight check (:mod:`wdrmpc.preflight`) all
build through these functions.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.config import (
    Formulation,
    Method,
    PVControl,
    Reformulation,
    ScenarioConfig,
    Target,
    VoltageRows,
)
from wdrmpc.data import expand_pv_units
from wdrmpc.dro import Exact1D
from wdrmpc.errors import ConfigError
from wdrmpc.mpc._dr import DRTerms, PerSampleDR, build_projected_dr, per_sample_reformulation
from wdrmpc.mpc._model import Stage2Model
from wdrmpc.mpc._phase_view import GridSource, feedback_voltage_shift, grid_source
from wdrmpc.mpc._rows import MarginCap, voltage_rows
from wdrmpc.mpc._spec import Curtailment, DGUnits, PlanBounds, Stage2Spec
from wdrmpc.tube import Stage1Result, TightenedSets, compute_stage1

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.network import Network, PhaseNetwork

__all__ = [
    "Prepared",
    "build_dr",
    "build_spec",
    "curtailable_pv",
    "degradation_cost_per_mwh",
    "feedback_margins",
    "network_samples",
    "prepare",
    "run_stage1",
    "select_voltage_rows",
    "setpoint_limits",
]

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


def build_spec(
    config: ScenarioConfig, network: Network | PhaseNetwork, data: ScenarioData,
    sets: TightenedSets, *, source: GridSource | None = None,
) -> Stage2Spec:
    """Assemble the stage-2 data from the scenario, the network, the data and the tube sets.

    A config with ``data.pv_units = "simbench"`` is expanded here as the data were
    (:func:`wdrmpc.data.expand_pv_units`), so its PV units match the data's columns.
    ``source`` replaces the grid :func:`grid_source` reads of ``network`` (a period's
    feeder at its taps, :mod:`wdrmpc.mpc._taps`).
    """
    config = expand_pv_units(config)
    # LinDistFlow on a tree, or LinDist3Flow on phases
    net = grid_source(network, config) if source is None else source
    n_pv = np.shape(data.pv_forecast_mw)[1]
    if len(config.pv) != n_pv:
        raise ConfigError(f"the config has {len(config.pv)} PV units but the scenario data "
                          f"{n_pv}: build the data from this config (wdrmpc.data.from_config)")
    gens = config.generators
    grid = config.grid
    node = net.device_nodes
    cut = curtailable_pv(config)
    forecast = np.asarray(data.pv_forecast_mw, dtype=float)
    n_slots = forecast.shape[0]
    dg = len(gens)
    grid_model = net.grid
    # the plan's limits per slot: the curtailment units' follow the forecast, [-forecast(t), 0]
    bounds = PlanBounds(
        unit_lo_mw=np.hstack([np.broadcast_to([g.p_min_mw for g in gens], (n_slots, dg)),
                             -forecast[:, cut]]),
        unit_hi_mw=np.hstack([np.broadcast_to([g.p_max_mw for g in gens], (n_slots, dg)),
                             np.zeros((n_slots, cut.size))]),
        p0_lo_mw=np.full(n_slots, float(grid.substation_p_min_mw)),
        p0_hi_mw=np.full(n_slots, float(grid.substation_p_max_mw)),
        v_lo_pu=np.full((n_slots, grid_model.n_nodes - 1),
                        grid.v_min_pu + grid.voltage_margin_pu),
        v_hi_pu=np.full((n_slots, grid_model.n_nodes - 1),
                        grid.v_max_pu - grid.voltage_margin_pu))
    cut_units = [config.pv[i] for i in cut]
    firm = np.array([i for i in cut if config.pv[i].control is PVControl.SETPOINT], dtype=np.int64)
    spec = Stage2Spec(
        grid=grid_model,
        v0_pu=grid.v0_pu if net.v0 is None else net.v0,  # a feeder's source: its own
        v_min_pu=grid.v_min_pu,
        v_max_pu=grid.v_max_pu,
        p_load_mw=np.asarray(net.p_load) * grid.load_scale,
        q_load_mvar=np.asarray(net.q_load) * grid.load_scale,
        dgs=DGUnits(nodes=np.asarray(node(gens), dtype=np.int64),
                    p_min_mw=np.array([g.p_min_mw for g in gens], dtype=float),
                    p_max_mw=np.array([g.p_max_mw for g in gens], dtype=float),
                    q_min_mvar=np.array([g.q_min_mvar for g in gens], dtype=float),
                    q_max_mvar=np.array([g.q_max_mvar for g in gens], dtype=float),
                    cost_per_mwh=np.array([g.cost_per_mwh for g in gens], dtype=float)),
        curtailment=Curtailment(
            pv=cut, rating_mw=np.array([p.rating_mw for p in cut_units], dtype=float),
            cost_per_mwh=np.array([p.curtailment_cost_per_mwh for p in cut_units], dtype=float),
            firm=firm),
        bounds=bounds,
        substation_in_rule=grid.substation_in_decision_rule,
        substation_cost_per_mwh=grid.substation_cost_per_mwh,
        substation_p_min_mw=grid.substation_p_min_mw,
        substation_p_max_mw=grid.substation_p_max_mw,
        pv_nodes=np.asarray(node(config.pv), dtype=np.int64),
        station_nodes=np.asarray(node(config.stations), dtype=np.int64),
        degradation_cost_per_mwh=degradation_cost_per_mwh(config),
        dt_h=config.time.dt_h,
        horizon=config.time.horizon,
        demand_multiplier=np.asarray(data.demand_multiplier),
        pv_forecast_mw=np.asarray(data.pv_forecast_mw),
        ev_demand_pred_mw=np.asarray(data.ev_demand_pred_mw),
        price_per_mwh=np.asarray(data.price_per_mwh),
        soc_lo_mwh=np.asarray(sets.z_lo),
        soc_hi_mwh=np.asarray(sets.z_hi),
        pb_lo_mw=np.asarray(sets.v_lo),
        pb_hi_mw=np.asarray(sets.v_hi),
        soft_penalty=config.solver.soft_penalty_per_unit,
        **_sensitivity(net, grid.v0_pu, config),
        v_margin_pu=grid.voltage_margin_pu,
        **_shunts(net, grid.v0_pu),
    )
    if not firm.size:
        return spec
    if config.method is Method.DETERMINISTIC:  # no margins: the setpoint may be the forecast
        return setpoint_limits(spec, data, level=None, epsilon=0.0, margin=False)
    risk = config.risk
    return setpoint_limits(spec, data, level=1.0 - risk.beta,
                           epsilon=0.0 if risk.auto_epsilon else risk.radius)


def setpoint_limits(spec: Stage2Spec, data: ScenarioData, *, level: float | None,
                    epsilon: float, margin: bool = True) -> Stage2Spec:
    """``spec`` with each setpoint unit's curtailment held above its DR-CVaR margin.

    A unit ``r`` under a firm setpoint ``forecast_r - c_r`` delivers it while its PV
    produces at least that, ``c_r + xi_r >= 0``; the DR-CVaR row of that event at
    ``level`` and radius ``epsilon`` is ``c_r >= sup_P CVaR_{1-level}(-xi_r)`` (exact 1-D
    worst case over the Wasserstein ball within the error's support, per slot), so the
    curtailment unit's upper limit ``pg = -c_r <= -margin`` per slot. ``level = None``:
    the support's worst case (the box: ``c_r >= forecast_r``, the unit off); ``margin =
    False``: no margin (the deterministic reference).
    """
    firm = np.asarray(spec.firm_pv, dtype=np.int64)
    if not firm.size:
        return spec
    fc = np.asarray(spec.pv_forecast_mw, dtype=float)[:, firm]  # (H, F)
    lo = np.asarray(data.pv_error_support[0], dtype=float)[:, firm]
    if not margin:
        need = np.zeros_like(fc)
    elif level is None:
        need = -lo
    else:
        x = -np.asarray(data.pv_errors_train, dtype=float)[:, :, firm]  # (N, H, F)
        n, h, f = x.shape
        need = Exact1D(x.reshape(n, h * f), epsilon, -lo.ravel()).value(level).reshape(h, f)
    need = np.clip(need, 0.0, fc)  # at most the forecast: the unit off is always possible
    hi_g = np.array(spec.bounds.unit_hi_mw, dtype=float)
    hi_g[:, spec.firm_units] = -need
    return dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, unit_hi_mw=hi_g))


def curtailable_pv(config: ScenarioConfig) -> np.ndarray:
    """Indices of the PV units whose curtailment the plan and the decision rule use: the
    ``curtailable`` ones, none with ``grid.pv_curtailment = false``."""
    if not config.grid.pv_curtailment:
        return np.zeros(0, dtype=np.int64)
    return np.array([i for i, p in enumerate(config.pv) if p.curtailable], dtype=np.int64)


def _sensitivity(net: GridSource, v0: float, config: ScenarioConfig) -> dict[str, Any]:
    """The sensitivity columns of every unit's node (and the root), never ``n x n``."""
    units = net.device_nodes([*config.generators, *config.pv, *config.stations])
    nodes = np.unique(np.concatenate([[0], units])).astype(np.int64)
    m_r, m_x = net.voltage_sensitivity_to(nodes, v0)
    return {"sensitivity_nodes": nodes, "sensitivity_pu_per_mw": m_r,
            "sensitivity_x_pu_per_mvar": m_x}


def _shunts(net: GridSource, v0: float) -> dict[str, Any]:
    """Constant shunt consumption at v0 for the LP (none for MATPOWER cases)."""
    p_inj, q_inj = net.shunt_injections(v0)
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
    n_slots = spec.n_slots
    gain = np.asarray(stage1.gain, dtype=float)
    ka = gain * np.asarray(stage1.lo)[:n_slots]
    kb = gain * np.asarray(stage1.hi)[:n_slots]
    k_min, k_max = np.minimum(ka, kb), np.maximum(ka, kb)  # (H, S)
    # each from its configured limit (so the tightening applies once however often asked)
    changes: dict[str, Any] = {
        "p0_lo_mw": spec.substation_p_min_mw - k_min.sum(axis=1),
        "p0_hi_mw": spec.substation_p_max_mw - k_max.sum(axis=1),
    }
    if voltage and spec.station_nodes.size:
        m_st = spec.sensitivity_to(spec.station_nodes)[1:]  # (L, S), >= 0 on a tree
        # min and max of M_st K e over the feedback box, for sensitivities of either sign
        # (phases; on a tree M_st >= 0 and they are k_min M_st, k_max M_st)
        up, dn = feedback_voltage_shift(m_st, k_min, k_max)
        changes["v_hi_pu"] = spec.v_plan_max_pu + up
        changes["v_lo_pu"] = spec.v_plan_min_pu + dn
    return dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, **changes))


def run_stage1(config: ScenarioConfig, data: ScenarioData) -> Stage1Result:
    """Stage 1 for the configured method: gain, tube bounds and tightened sets."""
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
        method=config.method,  # the tube stage keys on the method (FORMULATION section 5)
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


def network_samples(spec: Stage2Spec, data: ScenarioData
                    ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The training errors and their support as the network sees them: a setpoint unit's
    columns are zero (:meth:`~wdrmpc.mpc.Stage2Spec.network_errors`), so the DR rows and
    the decision rule answer only the errors that leave their unit."""
    lo, hi = data.pv_error_support
    return (spec.network_errors(data.pv_errors_train),
            (spec.network_errors(lo), spec.network_errors(hi)))


def select_voltage_rows(config: ScenarioConfig, spec: Stage2Spec, data: ScenarioData,
                        *, bounds_from: Stage2Spec | None = None, margins: bool = True,
                        dominance: bool = True) -> Stage2Spec:
    """The spec with :attr:`~wdrmpc.mpc.Stage2Spec.voltage_rows` set to the rows whose
    limits can bind (:func:`wdrmpc.mpc.voltage_rows`); unchanged under
    ``solver.voltage_rows = "all"``. ``bounds_from`` screens with another spec's bounds
    (the joint planner's widest ones, valid for every allocation it tries);
    ``margins = False`` for an LP without DR margins (the pre-flight check's), and
    ``dominance = False`` keeps every node that can bind."""
    if config.solver.voltage_rows is VoltageRows.ALL:
        return spec
    form = config.solver.formulation
    lipschitz = form is Formulation.LIPSCHITZ or (
        form is Formulation.PROJECTED and config.solver.dr_reformulation is Reformulation.LIPSCHITZ)
    if config.method is Method.DETERMINISTIC or not margins:
        cap = MarginCap.NONE
    elif config.risk.target is not Target.INDIVIDUAL:
        # rows at levels of their own: keep every row the support can reach
        cap = MarginCap.ROBUST
    else:
        cap = MarginCap.LIPSCHITZ if lipschitz else MarginCap.EXACT
    samples, support = network_samples(spec, data)
    rows = voltage_rows(
        spec if bounds_from is None else bounds_from, support,
        samples=samples, beta=config.risk.beta,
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
    samples, support = network_samples(spec, data)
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
        epsilon=risk.radius, method=per_sample_reformulation(form), n_gen=n_gen,
    )


@dataclass(frozen=True, eq=False)
class Prepared:
    """Stage 1, the stage-2 spec and a (possibly warm) model, with their offline times."""

    stage1: Stage1Result
    spec: Stage2Spec
    model: Stage2Model
    stage1_s: float = 0.0
    precompute_s: float = 0.0
    offline_s: float = 0.0


def prepare(config: ScenarioConfig, network: Network | PhaseNetwork, data: ScenarioData, *,
            stage1: Stage1Result | None = None, spec: Stage2Spec | None = None,
            dominance: bool = True) -> Prepared:
    """Stage 1, the stage-2 spec (the import kept clear of the battery feedback, the
    voltage rows screened) and its model, as the per-row target plans them.

    ``stage1`` and ``spec`` (unscreened) replace those built here: the joint target's
    planner hands in its tube at a candidate's levels and its spec, and gets the per-row
    rows at the candidate (``solver.joint_rows = "per-candidate"``); the pre-flight
    check hands in a spec without feedback margins. ``dominance = False`` keeps every
    voltage row that can bind (:func:`select_voltage_rows`)."""
    t_off = time.perf_counter()
    if stage1 is None:
        stage1 = run_stage1(config, data)
    stage1_s = time.perf_counter() - t_off
    if spec is None:
        spec = feedback_margins(build_spec(config, network, data, stage1.sets), stage1)
    t_pre = time.perf_counter()
    spec = select_voltage_rows(config, spec, data, dominance=dominance)
    dr = build_dr(config, spec, data)
    precompute_s = time.perf_counter() - t_pre
    model = Stage2Model(spec, dr, time_limit_s=config.solver.time_limit_s)
    return Prepared(stage1=stage1, spec=spec, model=model, stage1_s=stage1_s,
                    precompute_s=precompute_s, offline_s=time.perf_counter() - t_off)

