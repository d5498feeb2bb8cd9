"""The joint target's planner: closed loops at allocated levels, iterative risk allocation.

Under ``risk.target = "joint"`` every uncertain row of the run has its own budget
(:class:`~wdrmpc.dro.RiskAllocation`): the static rows through
:func:`~wdrmpc.mpc.build_level_dr`, the tube through
:func:`~wdrmpc.tube.tube_at_levels`, the substation and the voltages kept clear of the
battery feedback over that tube (:func:`~wdrmpc.mpc.feedback_margins`). One
persistent stage-2 LP serves every candidate: a new allocation or radius is pushed as a
warm update (:meth:`~wdrmpc.mpc.Stage2Model.reconfigure`).

Iterative risk allocation (Ono & Williams 2008) starts from uniform Bonferroni over all
rows of the applied slots, runs the closed loop, computes the budget each row *uses* at
the applied plan (the smallest level whose worst-case CVaR fits its margin: 0 for a row
that holds over the whole support), moves budget from the slack rows to the active ones
and repeats while the cost falls. The cheapest plan with no soft-fallback period is
returned, so the result is never costlier than uniform Bonferroni.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc._io import KeyedRecord
from wdrmpc.config import Allocation, Formulation, JointRows, Method, ScenarioConfig, Target
from wdrmpc.dro import (
    Exact1D,
    LipschitzRows,
    RiskAllocation,
    iterative_update,
    robust_rows,
    smallest_budget,
)
from wdrmpc.errors import TubeError
from wdrmpc.mpc import (
    DRTerms,
    PeriodStatus,
    PerSampleDR,
    Prepared,
    Stage2Model,
    build_level_dr,
    build_spec,
    feedback_margins,
    level_grid,
    per_sample_reformulation,
    prepare,
    run_stage1,
    select_voltage_rows,
    setpoint_limits,
)
from wdrmpc.simulation import ClosedLoop, assemble, run_periods
from wdrmpc.tube import Stage1Result, error_support, propagate_errors, tube_at_levels

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.network import Network, PhaseNetwork

__all__ = ["AllocationStep", "JointPlan", "JointPlanner", "PlannerInputs"]


@dataclass(frozen=True, eq=False)
class PlannerInputs:
    """What a :class:`JointPlanner` is built from, not yet built (its stage 1 and row
    screening cost seconds on a large grid): the split guarantees plan on their fit days
    only and never need the planner of all the training days."""

    config: ScenarioConfig
    network: Network | PhaseNetwork
    data: ScenarioData

    def build(self) -> JointPlanner:
        return JointPlanner(self.config, self.network, self.data)


@dataclass(frozen=True)
class AllocationStep(KeyedRecord):
    """One iteration of the allocation: cost, budget in use, active rows, soft periods."""

    iteration: int
    cost: float
    total_budget: float
    active_rows: int
    soft_periods: int
    seconds: float


@dataclass(frozen=True, eq=False)
class JointPlan:
    """The chosen allocation and its closed loop, with the iterations that led there."""

    allocation: RiskAllocation
    epsilon: float
    loop: ClosedLoop
    steps: tuple[AllocationStep, ...]
    bonferroni_cost: float


def _cost(loop: ClosedLoop) -> float:
    return float(loop.applied_cost()["total"])


def _n_soft(loop: ClosedLoop) -> int:
    return sum(p.status is PeriodStatus.SOFT for p in loop.periods)


def _one_level(alloc: RiskAllocation) -> float | None:
    """The level every static row of ``alloc`` has, when they share one above 0 (a
    candidate of the conformal calibration); None otherwise."""
    levels = np.unique(np.concatenate([np.ravel(alloc.applied(n)) for n in
                                       ("v_up", "v_lo", "g_up", "g_lo")]))
    return float(levels[0]) if levels.size == 1 and levels[0] > 0 else None


def _row_budgets(bound: Any, margin: np.ndarray, current: np.ndarray, full: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(used, need) of rows with worst-case CVaR ``bound(delta)`` (see ``JointPlanner.used``)."""
    used = smallest_budget(bound, margin, current)
    rob = bound(np.zeros_like(margin))
    now = bound(current)
    best = bound(np.full_like(margin, full))
    scale = np.maximum(np.abs(rob), 1e-9)
    binding = margin - now <= 1e-6 * scale + 1e-12
    saturated = now >= rob - 1e-9 * scale
    gain = rob - best
    need = np.zeros_like(margin)
    cand = binding & saturated
    can = cand & (gain > 1e-9 * scale)
    if np.any(can):
        target = rob - 0.25 * gain
        need[can] = smallest_budget(bound, target, np.full_like(margin, full))[can]
    need[cand & ~can] = np.inf
    return used, need


class JointPlanner:
    """Closed loops of one scenario at any allocation and radius, on one persistent LP.

    Parameters
    ----------
    config : the scenario. The tube follows the method: WDR-MPC's at the allocation's
        levels and radius, SAA-MPC's at those levels with radius 0 (empirical), and
        Normal MPC (no tube) and the Static method keep their own stage 1. The static
        rows follow the formulation: the projected one at the allocation's levels, a
        per-sample form (``lipschitz``, ``exact``) at the allocation's one level (the
        box by the projected rows).
    network, data : the network and the scenario data whose *training* sets are used
        (PV errors, disturbances); the held-out test sets are never read.
    """

    def __init__(self, config: ScenarioConfig, network: Network | PhaseNetwork,
                 data: ScenarioData) -> None:
        self.config = config
        self.network = network
        self.data = data
        t0 = time.perf_counter()
        # the gain (LMI design); the tube's own radius does not matter here, except for the
        # methods that keep their own stage 1 (at the configured radius, 0 for "auto")
        self.own_tube = config.method in (Method.NORMAL_MPC, Method.STATIC)
        radius = 0.0 if not self.own_tube or config.risk.auto_epsilon else config.risk.radius
        gain_cfg = dataclasses.replace(config, risk=dataclasses.replace(
            config.risk, epsilon=radius, target=Target.INDIVIDUAL))
        self.base_stage1 = run_stage1(gain_cfg, data)
        self._own_cfg = gain_cfg
        self._own: dict[int, tuple[Any, Stage1Result]] = {}
        self.stage1_s = time.perf_counter() - t0
        spec = build_spec(config, network, data, self.base_stage1.sets)
        # the voltage rows, screened with the widest bounds any allocation can give: the
        # untightened battery powers and the feedback over the error's whole support
        st = config.stations
        w_lo, w_hi = data.disturbance_model.support()
        e_lo, e_hi = error_support(w_lo, w_hi, self.base_stage1.a_cl)
        shape = np.shape(spec.pb_lo_mw)
        wide = feedback_margins(dataclasses.replace(
            spec, pb_lo_mw=np.broadcast_to(-np.array([s.p_discharge_max_mw for s in st]), shape),
            pb_hi_mw=np.broadcast_to(np.array([s.p_charge_max_mw for s in st]), shape)),
            dataclasses.replace(self.base_stage1, lo=e_lo, hi=e_hi), voltage=True)
        screened = select_voltage_rows(config, spec, data, bounds_from=wide)
        self.voltage_rows, self.voltage_sides = screened.voltage_rows, screened.voltage_sides
        self.rows = screened.row_nodes
        self.network_errors = spec.network_errors  # a setpoint unit's error stays at it
        self.m_rule = spec.sensitivity_to(spec.rule_nodes)[self.rows]
        self.m_res = spec.sensitivity_to(spec.pv_nodes)[self.rows]
        self.grid = level_grid(self.m_rule, self.m_res)
        self.n_slots = spec.n_slots
        self.n_rows = self.rows.size  # the voltage rows the shared LP keeps
        self.n_gen = spec.n_margin  # rule participants with limit rows (DGs, curtailment,
        # and the substation when it takes part)
        self.n_st = spec.station_nodes.size
        self.model: Stage2Model | None = None
        self.floor: RiskAllocation | None = None
        self.build_s = 0.0

    # ------------------------------------------------------------------ allocations
    def uniform(self, budget: float, epsilon: float = 0.0) -> RiskAllocation:
        """Uniform Bonferroni over the rows that can be violated within the support."""
        lo, hi = (np.asarray(a) for a in self.data.pv_error_support)
        w_lo, w_hi = self.data.disturbance_model.support()
        e_lo, e_hi = error_support(w_lo, w_hi, self.base_stage1.a_cl)
        floor = self.tube_floor(budget, epsilon)
        zero = RiskAllocation.zero(slots=self.n_slots, periods=self.config.time.periods,
                                   voltage_rows=self.n_rows, gens=self.n_gen, stations=self.n_st)
        self.floor = dataclasses.replace(zero, e_up=floor, e_lo=floor.copy())
        try:
            return RiskAllocation.uniform(
                budget, slots=self.n_slots, periods=self.config.time.periods,
                voltage_rows=self.n_rows, gens=self.n_gen, stations=self.n_st,
                uncertain_slot=np.any(hi - lo > 1e-12, axis=1),
                uncertain_error=(e_hi - e_lo) > 1e-12, error_floor=floor,
            )
        except ValueError as exc:
            tl = self.config.time.periods
            tau, j = np.unravel_index(np.argmax(floor[1 : tl + 1]), floor[1 : tl + 1].shape)
            raise TubeError(
                f"the joint target cannot fit the SoC tubes within 1 - beta = {budget:g}: "
                f"{exc}; the tube of station at bus {self.config.stations[int(j)].bus} at step "
                f"{int(tau) + 1} alone needs {2 * floor[int(tau) + 1, int(j)]:.3g} to fit its "
                "battery's SoC and power ranges; lower beta, use a larger battery, a smaller "
                "disturbance model, or risk.target = 'individual'"
            ) from None

    def tube_floor(self, budget: float, epsilon: float = 0.0, fill: float = 0.9) -> np.ndarray:
        """(T + 1, S) smallest budget per tube side with which each step's tube fits
        ``fill`` of its battery's SoC range and (through ``|K|``) its power range."""
        st = self.config.stations
        out = np.zeros((self.n_slots + 1, self.n_st))
        if not self.n_st or self.own_tube:
            return out
        w = np.asarray(self.data.disturbances_train)
        w_lo, w_hi = self.data.disturbance_model.support()
        a_cl = self.base_stage1.a_cl
        e = propagate_errors(w, a_cl)[:, 1:]  # (N, T, S)
        e_lo, e_hi = error_support(w_lo, w_hi, a_cl)
        k = np.abs(np.asarray(self.base_stage1.gain, dtype=float))
        width_soc = np.array([s.capacity_mwh - s.soc_min_mwh for s in st])
        width_pow = np.array([s.p_charge_max_mw + s.p_discharge_max_mw for s in st])
        with np.errstate(divide="ignore"):
            room = fill * np.minimum(width_soc, np.where(k > 0, width_pow / k, np.inf))
        n, t, s_n = e.shape
        x = e.reshape(n, t * s_n)
        eps = self.tube_radius(epsilon)
        up = Exact1D(x, eps, e_hi[1:].ravel())
        dn = Exact1D(-x, eps, -e_lo[1:].ravel())

        def width(delta: np.ndarray) -> np.ndarray:
            return up.value(delta) + dn.value(delta)

        margin = np.tile(room, t)
        # the applied errors share the budget; the tail beyond the run is outside it (any
        # level up to 1/2 keeps the tube a two-sided CVaR interval)
        cap = np.full((t, s_n), 0.5)
        cap[: self.config.time.periods] = budget / 2
        floor = smallest_budget(width, margin, cap.ravel())
        bad = width(floor) > margin * (1 + 1e-9)
        bad = bad.reshape(t, s_n)[: self.config.time.periods]
        if np.any(bad):
            tau, j = (int(i) for i in np.argwhere(bad)[0])
            raise TubeError(
                f"the joint target cannot fit the tube of station at bus {st[j].bus} at step "
                f"{tau + 1}: even with the whole budget 1 - beta = {budget:g} on it, the error's "
                f"tube is {width(floor)[tau * s_n + j]:.4g} MWh wide, more than {fill:.0%} of "
                f"the room its battery leaves ({room[j] / fill:.4g} MWh of SoC range or power "
                "range / |K|); lower beta, use a larger battery, or risk.target = 'individual' "
                "(--target individual)")
        out[1:] = floor.reshape(t, s_n)
        return out

    def _own_stage1(self, d: ScenarioData) -> Stage1Result:
        """The method's own stage 1 on ``d``'s training sequences (a fold's plan sees only
        its fold's), computed once per data set."""
        if d is self.data:
            return self.base_stage1
        key = id(d)
        if key not in self._own:
            self._own[key] = (d, run_stage1(self._own_cfg, d))  # d kept: its id stays its
        return self._own[key][1]

    def tube_radius(self, epsilon: float) -> float:
        """The tube's radius at static radius ``epsilon``: ``risk.epsilon_dynamic`` if
        set, 0 for SAA-MPC (the empirical tube), else ``epsilon``."""
        if self.config.risk.epsilon_dynamic is not None:
            return float(self.config.risk.epsilon_dynamic)
        return 0.0 if self.config.method is Method.SAA_MPC else float(epsilon)

    def robust(self) -> RiskAllocation:
        return RiskAllocation.zero(slots=self.n_slots, periods=self.config.time.periods,
                                   voltage_rows=self.n_rows, gens=self.n_gen, stations=self.n_st)

    # ------------------------------------------------------------------ one closed loop
    def problem(self, alloc: RiskAllocation, epsilon: float, data: ScenarioData | None = None,
                m_ref: np.ndarray | None = None) -> Prepared:
        """Stage 1, spec and (warm) model at ``alloc`` and radius ``epsilon``."""
        d = self.data if data is None else data
        cfg = self.config
        st = cfg.stations
        t0 = time.perf_counter()
        e_up, e_lo = np.array(alloc.e_up), np.array(alloc.e_lo)
        if self.floor is not None:  # the tail beyond the run is outside the budget: any
            tail = slice(cfg.time.periods + 1, None)  # level is allowed; keep its tube fitting
            e_up[tail] = np.maximum(e_up[tail], self.floor.e_up[tail])
            e_lo[tail] = np.maximum(e_lo[tail], self.floor.e_lo[tail])
        stage1 = self._own_stage1(d) if self.own_tube else tube_at_levels(
            self.base_stage1, d.disturbances_train, d.disturbance_model.support(),
            e_up, e_lo, self.tube_radius(epsilon),
            soc_min=[s.soc_min_mwh for s in st], soc_max=[s.capacity_mwh for s in st],
            p_ch_max=[s.p_charge_max_mw for s in st],
            p_dch_max=[s.p_discharge_max_mw for s in st],
        )
        full = feedback_margins(build_spec(cfg, self.network, d, stage1.sets), stage1,
                                voltage=True)
        if full.firm_pv.size and cfg.method is not Method.DETERMINISTIC:
            # the setpoint rows at the candidate's level (the box where it has none)
            full = setpoint_limits(full, d, level=_one_level(alloc), epsilon=float(epsilon))
        level = self._candidate_level(alloc)
        if level is not None:  # the per-row rows at this candidate, screened at it
            own = dataclasses.replace(cfg, risk=dataclasses.replace(
                cfg.risk, target=Target.INDIVIDUAL, beta=1.0 - level, epsilon=float(epsilon)))
            t1 = time.perf_counter()
            prep = prepare(own, self.network, d, stage1=stage1, spec=full)
            self.model, self.build_s = None, prep.model.build_s  # the shared LP is not this
            return dataclasses.replace(prep, stage1_s=t1 - t0,
                                       offline_s=time.perf_counter() - t0)
        spec = dataclasses.replace(full, voltage_rows=self.voltage_rows,
                                   voltage_sides=self.voltage_sides)
        t1 = time.perf_counter()
        dr = self._dr(alloc, epsilon, d, m_ref)
        t2 = time.perf_counter()
        if (self.model is None or isinstance(dr, PerSampleDR)
                or isinstance(self.model.dr, PerSampleDR)):  # a per-sample form's rows
            # change with the level and radius: every candidate builds its model
            self.model = Stage2Model(spec, dr, time_limit_s=cfg.solver.time_limit_s)
            self.build_s = self.model.build_s
        else:
            self.model.reconfigure(spec, dr)
        return Prepared(stage1=stage1, spec=spec, model=self.model, stage1_s=t1 - t0,
                        precompute_s=t2 - t1, offline_s=time.perf_counter() - t0)

    def _candidate_level(self, alloc: RiskAllocation) -> float | None:
        """The one level of ``alloc``'s static rows where ``solver.joint_rows =
        "per-candidate"`` gives it the per-row projected rows (None: the shared LP)."""
        if (self.config.solver.joint_rows is not JointRows.PER_CANDIDATE
                or self.config.solver.formulation is not Formulation.PROJECTED):
            return None
        return _one_level(alloc)

    def _dr(self, alloc: RiskAllocation, epsilon: float, d: ScenarioData, m_ref: np.ndarray | None
            ) -> DRTerms:
        """The static rows at ``alloc`` and ``epsilon`` in the configured formulation."""
        samples = self.network_errors(d.pv_errors_train)
        lo, hi = d.pv_error_support
        support = (self.network_errors(lo), self.network_errors(hi))
        form = self.config.solver.formulation
        level = None if form is Formulation.PROJECTED else _one_level(alloc)
        if level is not None:  # one level: the per-sample rows
            return PerSampleDR(
                m_rule=self.m_rule, m_res=self.m_res, samples=samples,
                support=support, beta=1.0 - level,
                epsilon=epsilon, method=per_sample_reformulation(form), n_gen=self.n_gen)
        return build_level_dr(
            m_rule=self.m_rule, m_res=self.m_res, samples=samples,
            support=support, epsilon=epsilon, allocation=alloc, n_gen=self.n_gen,
            grid=self.grid, m_ref=m_ref, sides=self.voltage_sides,
        )

    def run(self, alloc: RiskAllocation, epsilon: float, data: ScenarioData | None = None,
            m_ref: np.ndarray | None = None, *, fallback: bool = True) -> ClosedLoop:
        """The closed loop at ``alloc`` and ``epsilon`` (warm re-solve of the one LP).

        ``fallback = False`` raises :class:`~wdrmpc.errors.HardInfeasibleError` at the
        first period that would need the soft problem (the calibration's fold plans)."""
        prep = self.problem(alloc, epsilon, data, m_ref)
        results, soc = run_periods(prep.model, self.config, fallback=fallback)
        return assemble(self.config, prep.spec, prep.stage1, results, soc,
                        offline_s=prep.offline_s, stage1_s=prep.stage1_s,
                        precompute_s=prep.precompute_s, build_s=self.build_s)

    # ------------------------------------------------------------------ used budgets
    def used(self, loop: ClosedLoop, alloc: RiskAllocation, epsilon: float,
             data: ScenarioData | None = None) -> tuple[RiskAllocation, RiskAllocation]:
        """Per row, the budget it uses at the plan and the budget it would need.

        ``used``: the smallest budget whose worst-case CVaR fits the row's margin.
        ``need``: for a binding row held at the robust value (its budget too small to
        lower the bound), the smallest budget that buys a quarter of the largest possible
        reduction (``inf`` if none can); 0 for every other row.
        """
        d = self.data if data is None else data
        spec = loop.spec
        tl = self.config.time.periods
        xs = self.network_errors(d.pv_errors_train)[:, :tl]  # (N, Tl, R)
        lo_s, hi_s = (self.network_errors(a)[:tl] for a in d.pv_error_support)
        tot = xs.sum(axis=2)
        g = self.n_gen
        alpha_g = loop.alpha[:, :g]
        out = {n: np.zeros_like(getattr(alloc, n)) for n in
               ("v_up", "v_lo", "g_up", "g_lo", "e_up", "e_lo")}
        need = {n: np.zeros_like(v) for n, v in out.items()}
        budget = 1.0 - self.config.risk.beta

        # generator rows (and the substation's, in the rule), columns (t, g)
        x = np.repeat(tot, g, axis=1)
        a = alpha_g.ravel()
        m_lo, m_hi = (lim[:tl] for lim in spec.margin_limits())
        units = np.column_stack([loop.pg, loop.p0]) if spec.substation_in_rule else loop.pg
        for name, sign, hi, margin in (
            ("g_up", -1.0, np.repeat(-lo_s.sum(axis=1), g), m_hi - units),
            ("g_lo", 1.0, np.repeat(hi_s.sum(axis=1), g), units - m_lo),
        ):
            ex = Exact1D(sign * x, epsilon, hi)
            u, nd = _row_budgets(lambda d, ex=ex: a * ex.value(d), margin.ravel(),
                                 alloc.applied(name).ravel(), budget)
            out[name][:tl], need[name][:tl] = u.reshape(tl, g), nd.reshape(tl, g)

        # voltage rows at the applied m = M[k, rule] alpha, every slot at once
        v = loop.v[:, self.rows]
        hi_row = spec.bounds.v_hi_pu[:, self.rows - 1]
        lo_row = spec.bounds.v_lo_pu[:, self.rows - 1]
        m_t = loop.alpha @ self.m_rule.T  # (Tl, L)
        c = self.m_res[None, :, :] - m_t[:, :, None]  # (Tl, L, R)
        vals = np.einsum("tlr,ntr->tln", c, xs).reshape(tl * self.n_rows, xs.shape[0])
        c2 = c.reshape(tl * self.n_rows, c.shape[-1])
        lo_rep = np.repeat(lo_s, self.n_rows, axis=0)
        hi_rep = np.repeat(hi_s, self.n_rows, axis=0)
        for name, sign, margin in (("v_up", 1.0, hi_row[:tl] - v),
                                   ("v_lo", -1.0, v - lo_row[:tl])):
            rob = robust_rows(sign * c2, lo_rep, hi_rep)
            lip = LipschitzRows(sign * vals, epsilon * np.abs(c2).max(axis=1, initial=0.0))
            u, nd = _row_budgets(lambda d, lip=lip, rob=rob: np.minimum(lip.value(d), rob),
                                 margin.ravel(), alloc.applied(name).ravel(), budget)
            out[name][:tl] = u.reshape(tl, self.n_rows)
            need[name][:tl] = nd.reshape(tl, self.n_rows)

        # tube rows e(tau), tau = 1..Tl: SoC at tau, battery power and import of slot tau
        if self.n_st:
            self._used_tube(loop, alloc, epsilon, d, out, need, budget)
        return (dataclasses.replace(alloc, **out, label="used"),
                dataclasses.replace(alloc, **need, label="need"))

    def _used_tube(self, loop: ClosedLoop, alloc: RiskAllocation, epsilon: float,
                   d: ScenarioData,
                   out: dict[str, np.ndarray], need: dict[str, np.ndarray],
                   budget: float) -> None:
        cfg = self.config
        tl = cfg.time.periods
        stage1: Stage1Result = loop.stage1
        st = cfg.stations
        c_lo = np.array([s.soc_min_mwh for s in st])
        c_hi = np.array([s.capacity_mwh for s in st])
        p_ch = np.array([s.p_charge_max_mw for s in st])
        p_dch = np.array([s.p_discharge_max_mw for s in st])
        w = np.asarray(d.disturbances_train)
        lo_w, hi_w = d.disturbance_model.support()
        e = propagate_errors(w, stage1.a_cl)[:, 1 : tl + 1]  # (N, Tl, S)
        e_lo, e_hi = error_support(lo_w, hi_w, stage1.a_cl)
        k = np.asarray(stage1.gain)
        allow_hi = c_hi[None] - loop.soc[1 : tl + 1]  # (Tl, S)
        allow_lo = c_lo[None] - loop.soc[1 : tl + 1]
        pb_next = np.vstack([loop.pb[1:], np.full((1, self.n_st), np.nan)])  # slot tau
        with np.errstate(divide="ignore", invalid="ignore"):
            neg = k < 0
            p_hi = np.where(neg, (pb_next + p_dch) / -k, np.inf)
            p_lo = np.where(neg, -(p_ch - pb_next) / -k, -np.inf)
        allow_hi = np.fmin(allow_hi, np.where(np.isnan(p_hi), np.inf, p_hi))
        allow_lo = np.fmax(allow_lo, np.where(np.isnan(p_lo), -np.inf, p_lo))
        n = e.shape[0]
        x = e.reshape(n, -1)
        for name, sign, hi, margin in (
            ("e_up", 1.0, e_hi[1 : tl + 1].ravel(), allow_hi.ravel()),
            ("e_lo", -1.0, -e_lo[1 : tl + 1].ravel(), -allow_lo.ravel()),
        ):
            ex = Exact1D(sign * x, epsilon, hi)
            u, nd = _row_budgets(ex.value, margin, alloc.applied(name).ravel(), budget)
            out[name][1 : tl + 1] = u.reshape(tl, -1)
            need[name][1 : tl + 1] = nd.reshape(tl, -1)
        # the import's rows: a binding import bound makes the slot's tube rows active
        spec = loop.spec
        tol = 1e-7
        p0 = loop.p0
        at_lo = p0[1:] <= spec.bounds.p0_lo_mw[1:tl] + tol  # slot tau = 1..Tl-1
        at_hi = p0[1:] >= spec.bounds.p0_hi_mw[1:tl] - tol
        # K < 0: the import falls when e rises (e_up binds the lower import limit)
        out["e_up"][1:tl] = np.where(at_lo[:, None], alloc.e_up[1:tl], out["e_up"][1:tl])
        out["e_lo"][1:tl] = np.where(at_hi[:, None], alloc.e_lo[1:tl], out["e_lo"][1:tl])

    # ------------------------------------------------------------------ allocation
    def allocate(
        self,
        epsilon: float,
        *,
        start: RiskAllocation | None = None,
        method: Allocation = Allocation.ITERATIVE,
        max_iter: int = 15,
        rel_tol: float = 1e-4,
        data: ScenarioData | None = None,
    ) -> JointPlan:
        """Allocate ``1 - beta`` over the run's rows at radius ``epsilon``.

        ``method``: ``Allocation.ITERATIVE`` (default), ``Allocation.BONFERRONI`` (uniform
        only) or ``Allocation.ROBUST`` (no budget: the support box schedule).
        """
        if not isinstance(method, Allocation) or method is Allocation.CONFORMAL:
            raise ValueError(f"method must be Allocation.ITERATIVE, BONFERRONI or ROBUST, "
                             f"got {method!r}")
        budget = 1.0 - self.config.risk.beta
        if method is Allocation.ROBUST:
            alloc = self.robust()
            t0 = time.perf_counter()
            loop = self.run(alloc, epsilon, data)
            c = _cost(loop)
            step = AllocationStep(0, c, 0.0, 0, _n_soft(loop), time.perf_counter() - t0)
            return JointPlan(alloc, epsilon, loop, (step,), float("nan"))
        alloc = (start if start is not None else self.uniform(budget, epsilon)).with_tail()
        steps: list[AllocationStep] = []
        best: tuple[float, RiskAllocation, ClosedLoop] | None = None
        fallback: tuple[RiskAllocation, ClosedLoop] | None = None
        bonf_cost = float("nan")
        m_ref: np.ndarray | None = None
        iterative = method is Allocation.ITERATIVE
        for it in range(max_iter if iterative else 1):
            t0 = time.perf_counter()
            loop = self.run(alloc, epsilon, data, m_ref)
            cost, soft = _cost(loop), _n_soft(loop)
            if it == 0:
                bonf_cost = cost
            used, need = self.used(loop, alloc, epsilon, data)
            nxt, n_active = iterative_update(alloc, used, budget, need=need, floor=self.floor)
            steps.append(AllocationStep(it, cost, alloc.total(), n_active, soft,
                                        time.perf_counter() - t0))
            if fallback is None:
                fallback = (alloc, loop)
            if soft == 0 and (best is None or cost < best[0] - 1e-9):
                best = (cost, alloc, loop)
            if not iterative or n_active == 0:
                break
            # converged when the budget stops moving (the cost need not fall every step:
            # the first steps only drain the slack rows)
            moved = sum(float(np.abs(nxt.applied(n) - alloc.applied(n)).sum())
                        for n in ("v_up", "v_lo", "g_up", "g_lo", "e_up", "e_lo"))
            if moved < rel_tol * budget:
                break
            # or when the best cost has stopped falling over the last three iterations
            costs = [st.cost for st in steps if st.soft_periods == 0]
            if len(costs) > 3 and min(costs[:-3]) - min(costs) < rel_tol * 0.1 * abs(costs[0]):
                break
            m_app = loop.alpha @ self.m_rule.T  # (Tl, L): each applied slot's m
            m_ref = np.vstack([m_app, np.repeat(m_app[-1:], self.n_slots - len(m_app), axis=0)])
            alloc = nxt
        if best is None:
            assert fallback is not None
            alloc_b, loop_b = fallback
        else:
            _, alloc_b, loop_b = best
        return JointPlan(alloc_b, epsilon, loop_b, tuple(steps), bonf_cost)
