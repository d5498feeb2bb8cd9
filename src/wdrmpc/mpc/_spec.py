"""Everything the stage-2 problem needs, as one immutable value."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from wdrmpc.families import Readout
    from wdrmpc.mpc._grid import GridModel
    from wdrmpc.mpc._phase import PhaseSpec

__all__ = ["Curtailment", "DGUnits", "PlanBounds", "Stage2Spec", "cost_parts"]


@dataclass(frozen=True, eq=False, kw_only=True)
class DGUnits:
    """The dispatchable generators: node, active and reactive limits (MW, MVAr) and cost
    ($/MWh) of each."""

    nodes: np.ndarray
    p_min_mw: np.ndarray
    p_max_mw: np.ndarray
    q_min_mvar: np.ndarray
    q_max_mvar: np.ndarray
    cost_per_mwh: np.ndarray


@dataclass(frozen=True, eq=False, kw_only=True)
class Curtailment:
    """The curtailable PV units (``pv``: indices into the spec's ``pv_nodes``, sorted): the
    plan may curtail each by up to its forecast (docs/formulation.md, item 16), at
    ``cost_per_mwh`` curtailed; ``rating_mw`` bounds it over the day. ``firm`` (a subset)
    are under a firm setpoint (``control = "setpoint"``, item 17): a planned output at
    most the forecast less a DR-CVaR margin, no share of the decision rule, the unit's
    error kept at the unit (:meth:`Stage2Spec.network_errors`)."""

    pv: np.ndarray
    rating_mw: np.ndarray
    cost_per_mwh: np.ndarray
    firm: np.ndarray

    @classmethod
    def none(cls) -> Curtailment:
        """No curtailable unit."""
        empty = np.zeros(0)
        return cls(pv=np.zeros(0, dtype=np.int64), rating_mw=empty, cost_per_mwh=empty,
                   firm=np.zeros(0, dtype=np.int64))


@dataclass(frozen=True, eq=False, kw_only=True)
class PlanBounds:
    """The limits the plan keeps in each absolute slot, each resolved once where the
    spec is built or tightened (:func:`~wdrmpc.mpc.build_spec`,
    :func:`~wdrmpc.mpc.setpoint_limits`, :func:`~wdrmpc.mpc.feedback_margins`):

    * ``unit_lo_mw``, ``unit_hi_mw`` ``(H, G)``: every rule unit's output (a DG's
      rating; a PV unit's curtailment ``[-forecast(t), 0]``, a setpoint unit's upper
      limit minus its DR-CVaR margin);
    * ``p0_lo_mw``, ``p0_hi_mw`` ``(H,)``: the substation import (the configured limits,
      less the tube of the battery feedback ``sum_k K e_k`` it balances);
    * ``v_lo_pu``, ``v_hi_pu`` ``(H, n - 1)``: each non-root node's voltage rows (the
      limits less the AC-loss margin, and under the joint target less the feedback's
      voltage effect).
    """

    unit_lo_mw: np.ndarray
    unit_hi_mw: np.ndarray
    p0_lo_mw: np.ndarray
    p0_hi_mw: np.ndarray
    v_lo_pu: np.ndarray
    v_hi_pu: np.ndarray

    @classmethod
    def constant(cls, n_slots: int, n_nodes: int, *, unit_lo_mw: np.ndarray,
                 unit_hi_mw: np.ndarray, p0_lo_mw: float, p0_hi_mw: float, v_lo_pu: float,
                 v_hi_pu: float) -> PlanBounds:
        """The same limits in every slot (and the same voltage limits at every node)."""
        g = np.asarray(unit_lo_mw).size
        return cls(unit_lo_mw=np.broadcast_to(np.asarray(unit_lo_mw, float), (n_slots, g)),
                   unit_hi_mw=np.broadcast_to(np.asarray(unit_hi_mw, float), (n_slots, g)),
                   p0_lo_mw=np.full(n_slots, float(p0_lo_mw)),
                   p0_hi_mw=np.full(n_slots, float(p0_hi_mw)),
                   v_lo_pu=np.full((n_slots, n_nodes - 1), float(v_lo_pu)),
                   v_hi_pu=np.full((n_slots, n_nodes - 1), float(v_hi_pu)))


@dataclass(frozen=True, kw_only=True)
class Stage2Spec:
    """Data of the stage-2 problem over absolute slots ``0..H-1``.

    Node indices are 0-based positions in the network (root = 0). Powers in MW and
    MVAr, energies in MWh, voltages in p.u., money in $.
    """

    #: the grid the problem stands on: LinDistFlow on a tree or LinDist3Flow on phases
    #: (:class:`~wdrmpc.mpc.GridModel`): its nodes, names and the map from injections to
    #: voltages
    grid: GridModel
    v0_pu: float
    v_min_pu: float
    v_max_pu: float
    p_load_mw: np.ndarray
    q_load_mvar: np.ndarray
    #: the dispatchable generators (:class:`DGUnits`)
    dgs: DGUnits
    substation_in_rule: bool
    substation_cost_per_mwh: float
    substation_p_min_mw: float
    substation_p_max_mw: float
    pv_nodes: np.ndarray
    station_nodes: np.ndarray
    degradation_cost_per_mwh: np.ndarray
    dt_h: float
    horizon: int
    demand_multiplier: np.ndarray
    pv_forecast_mw: np.ndarray
    ev_demand_pred_mw: np.ndarray
    price_per_mwh: np.ndarray
    #: the tightened sets of stage 1 (FORMULATION (4)): the nominal SoC's ``Z(k)``
    #: ``(H + 1, S)`` (MWh) and the nominal battery power's ``V(k)`` ``(H, S)`` (MW)
    soc_lo_mwh: np.ndarray
    soc_hi_mwh: np.ndarray
    pb_lo_mw: np.ndarray
    pb_hi_mw: np.ndarray
    soft_penalty: float = 1.0e5
    #: Columns of the LinDistFlow sensitivity for the nodes ``sensitivity_nodes`` (sorted,
    #: unique; every DG, PV, station and rule node): ``(n, C)`` p.u. per MW (``m_r``) and
    #: per MVAr (``m_x``). Never the ``n x n`` matrix (240 MB at 5,477 nodes).
    sensitivity_nodes: np.ndarray
    sensitivity_pu_per_mw: np.ndarray
    sensitivity_x_pu_per_mvar: np.ndarray
    v_margin_pu: float = 0.0
    #: the limits the plan keeps in each slot, each resolved once (:class:`PlanBounds`);
    #: the fields above are the configured limits, which the evaluation judges by
    bounds: PlanBounds
    # constant shunt consumption at v0 (line charging: negative q), MW / MVAr per node;
    # enters the LP's balance rows, not load_p_mw / load_q_mvar (the AC check models
    # the shunts itself)
    shunt_p_mw: np.ndarray | None = None
    shunt_q_mvar: np.ndarray | None = None
    #: Nodes whose voltage limits get rows in the LP (sorted non-root indices), from
    #: :func:`wdrmpc.mpc.voltage_rows`; None: every non-root node. The plan's voltages
    #: cover every node either way.
    voltage_rows: np.ndarray | None = None
    #: (H, 2, K) whether the upper / lower limit of each row node can bind in each slot (a
    #: side that cannot gets a free row and free margin cuts there); None: everywhere
    voltage_sides: np.ndarray | None = None
    #: the curtailable PV units (:class:`Curtailment`; none by default)
    curtailment: Curtailment = field(default_factory=lambda: Curtailment.none())

    @property
    def phases(self) -> PhaseSpec | None:
        """A phase grid's LinDist3Flow data (:class:`~wdrmpc.mpc.PhaseSpec`; the OpenDSS
        AC check reads it); None on a tree."""
        return self.grid.phases

    # ---- the decision rule's units: the DGs, then the PV units' curtailment. The LP gives
    # each an output column ``pg`` (a curtailment unit's is minus the MW it curtails, in
    # [-forecast(t), 0], at minus the curtailment cost), a share ``alpha`` and margin rows
    # (docs/formulation.md, items 16 and 17); the substation follows them in the rule.
    @property
    def n_dg(self) -> int:
        """The dispatchable generators."""
        return int(self.dgs.nodes.size)

    @property
    def n_curtailment(self) -> int:
        """The PV curtailment units (the rule's units after the DGs)."""
        return int(self.curtailment.pv.size)

    @property
    def curtail_pv(self) -> np.ndarray:
        """The curtailable PV units (indices into :attr:`pv_nodes`)."""
        return self.curtailment.pv

    @property
    def firm_pv(self) -> np.ndarray:
        """The PV units under a firm setpoint (indices into :attr:`pv_nodes`)."""
        return self.curtailment.firm

    @property
    def unit_nodes(self) -> np.ndarray:
        """The node of each of the rule's units: the DGs', then the curtailed PV units'."""
        return np.concatenate([self.dgs.nodes, self.pv_nodes[self.curtailment.pv]]
                              ).astype(np.int64)

    @property
    def unit_p_min_mw(self) -> np.ndarray:
        """Each unit's lowest output over the day (a curtailment unit's: minus its rating)."""
        return np.concatenate([self.dgs.p_min_mw, -self.curtailment.rating_mw])

    @property
    def unit_p_max_mw(self) -> np.ndarray:
        """Each unit's highest output (a curtailment unit's: 0, nothing curtailed)."""
        return np.concatenate([self.dgs.p_max_mw, np.zeros(self.n_curtailment)])

    @property
    def unit_q_min_mvar(self) -> np.ndarray:
        return np.concatenate([self.dgs.q_min_mvar, np.zeros(self.n_curtailment)])

    @property
    def unit_q_max_mvar(self) -> np.ndarray:
        return np.concatenate([self.dgs.q_max_mvar, np.zeros(self.n_curtailment)])

    @property
    def unit_cost_per_mwh(self) -> np.ndarray:
        """Cost per MWh of each unit's output ``pg``: a DG's; minus the curtailment cost."""
        return np.concatenate([self.dgs.cost_per_mwh, -self.curtailment.cost_per_mwh])

    @property
    def readouts(self) -> tuple[Readout, ...]:
        """The rows the network families declare (the ``thermal`` family's branch flows,
        the ``voltage_unbalance`` family's phase deviations;
        :class:`~wdrmpc.families.Readout`): spec nodes after the grid's own, limit rows
        of the LP as the voltages are (:mod:`wdrmpc.mpc._family_rows`)."""
        return self.grid.readouts

    def family_readout(self, family: str) -> Readout | None:
        """The placed rows of the network family called ``family`` (None: none here)."""
        return next((r for r in self.readouts if r.family == family), None)

    def family_values(self, family: str, v: np.ndarray) -> np.ndarray:
        """``(..., E)`` the rows of ``family`` in its own unit from the spec nodes'
        readings ``v`` ``(..., n)`` (none: an empty last axis)."""
        ro = self.family_readout(family)
        if ro is None:
            return np.zeros((*np.shape(v)[:-1], 0))
        out: np.ndarray = ro.unit_values(np.moveaxis(np.asarray(v)[..., ro.nodes], -1, 0))
        return np.moveaxis(out, 0, -1)

    @property
    def unbalance_nodes(self) -> np.ndarray:
        """The spec nodes of the ``voltage_unbalance`` family's rows (a phase's deviation
        from its bus's mean); none on a tree."""
        ro = self.family_readout("voltage_unbalance")
        return np.zeros(0, dtype=np.int64) if ro is None else ro.nodes

    def unbalance_deviation(self, v: np.ndarray) -> np.ndarray:
        """``(..., U)`` each unbalance row's phase deviation from its bus's mean voltage
        (p.u.) from the spec nodes' readings ``v`` ``(..., n)``."""
        return self.family_values("voltage_unbalance", v)

    @property
    def voltage_nodes(self) -> np.ndarray:
        """The spec nodes that are a voltage magnitude: every node of a tree; a phase
        grid's phase nodes (its balanced injection nodes read their phases' mean, and the
        rows the families declare are no voltage)."""
        return self.grid.voltage_nodes

    @property
    def node_names(self) -> np.ndarray:
        """Each spec node as a user names it: its bus number, or on a phase grid
        ``"bus.phase"`` as OpenDSS names the phase (``"632.1"``)."""
        return self.grid.node_names

    @property
    def voltage_model(self) -> str:
        """The linear power flow the spec's voltages come from."""
        return self.grid.name

    @property
    def firm_units(self) -> np.ndarray:
        """Generator (and rule-share) positions of the setpoint units' curtailment."""
        return (self.n_dg + np.searchsorted(self.curtail_pv, self.firm_pv)).astype(np.int64)

    def network_errors(self, xi: np.ndarray) -> np.ndarray:
        """The PV errors ``(..., R)`` the network sees: a setpoint unit's error stays at the
        unit (its output is the setpoint while it produces at least that), so its column is
        zero; ``xi`` itself where no unit has a setpoint."""
        xi = np.asarray(xi, dtype=float)
        if self.firm_pv.size == 0:
            return xi
        out = xi.copy()
        out[..., self.firm_pv] = 0.0
        return out

    @property
    def n_margin(self) -> int:
        """Rule participants with limit rows (DR-CVaR margins): every unit, and the
        substation when it takes part in the decision rule."""
        return int(self.unit_nodes.size + (1 if self.substation_in_rule else 0))

    def unit_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(H, G)`` lower and upper active-power limits of every unit per slot."""
        return self.bounds.unit_lo_mw, self.bounds.unit_hi_mw

    def margin_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(H, n_margin)`` limits of the margin rows: the units', then the
        substation's import (:attr:`PlanBounds.p0_lo_mw`) if it is in the rule."""
        lo, hi = self.unit_limits()
        if not self.substation_in_rule:
            return lo, hi
        b = self.bounds
        return np.column_stack([lo, b.p0_lo_mw]), np.column_stack([hi, b.p0_hi_mw])

    @property
    def row_nodes(self) -> np.ndarray:
        """The nodes with voltage rows (:attr:`voltage_rows`, default every non-root node)."""
        if self.voltage_rows is None:
            return np.arange(1, self.n_nodes, dtype=np.int64)
        return np.asarray(self.voltage_rows, dtype=np.int64)

    def bus_label(self, node: int) -> int | str:
        """The bus of node ``node`` as a user names it: its number, or on a phase grid
        its OpenDSS name where that is not a whole number (``"rg60"``)."""
        return self.grid.bus_label(node)

    @property
    def v_plan_min_pu(self) -> float:
        """Lower voltage limit the LinDistFlow plan keeps (limit plus the AC-loss margin)."""
        return self.v_min_pu + self.v_margin_pu

    @property
    def v_plan_max_pu(self) -> float:
        """Upper voltage limit the LinDistFlow plan keeps (limit minus the AC-loss margin)."""
        return self.v_max_pu - self.v_margin_pu

    @property
    def n_nodes(self) -> int:
        return self.grid.n_nodes

    @property
    def n_slots(self) -> int:
        return int(self.demand_multiplier.shape[0])

    @property
    def load_p_mw(self) -> np.ndarray:
        """``(H, n)`` active loads per slot: the multiplier is ``(H,)`` or per node ``(H, n)``."""
        return _per_node(self.demand_multiplier, self.p_load_mw)

    @property
    def load_q_mvar(self) -> np.ndarray:
        """``(H, n)`` reactive loads per slot (same multiplier as the active loads)."""
        return _per_node(self.demand_multiplier, self.q_load_mvar)

    @property
    def rule_nodes(self) -> np.ndarray:
        """Nodes of the decision-rule participants (DGs, then the substation if it takes part)."""
        if self.substation_in_rule:
            return np.concatenate([self.unit_nodes, [0]]).astype(np.int64)
        return np.asarray(self.unit_nodes, dtype=np.int64)

    def sensitivity_to(self, nodes: np.ndarray, *, reactive: bool = False) -> np.ndarray:
        """``(n, len(nodes))`` columns ``M[:, nodes]`` of the LinDistFlow sensitivity
        ``M[k, j] = dV_k / dp_j`` (p.u. per MW; per MVAr with ``reactive``), row 0 zero.

        ``nodes`` must be among :attr:`sensitivity_nodes` (the units' nodes); the columns
        come from :meth:`wdrmpc.network.Network.voltage_sensitivity_to` when the spec is
        built.
        """
        nodes = np.asarray(nodes, dtype=np.int64).reshape(-1)
        pos = np.searchsorted(self.sensitivity_nodes, nodes)
        pos = np.minimum(pos, max(self.sensitivity_nodes.size - 1, 0))
        if nodes.size and (self.sensitivity_nodes.size == 0
                           or np.any(self.sensitivity_nodes[pos] != nodes)):
            missing = sorted(set(nodes.tolist()) - set(self.sensitivity_nodes.tolist()))
            raise ValueError(f"no sensitivity columns for nodes {missing}: the spec holds "
                             f"columns for {self.sensitivity_nodes.tolist()} only")
        m = self.sensitivity_x_pu_per_mvar if reactive else self.sensitivity_pu_per_mw
        out: np.ndarray = m[:, pos]
        return out


def cost_parts(spec: Stage2Spec, pg: np.ndarray, p0: np.ndarray, pb: np.ndarray,
               pb_abs: np.ndarray, price: np.ndarray) -> dict[str, float]:
    """Cost ($) of a schedule by part; ``curtailment`` only where the spec has PV
    curtailment units (their ``pg`` is minus the curtailed power, their cost negative)."""
    dt = spec.dt_h
    cost = spec.unit_cost_per_mwh
    g = spec.n_dg
    parts = {
        "generation": float(np.sum(pg[:, :g] @ cost[:g]) * dt),
        "substation": float(np.sum(p0) * spec.substation_cost_per_mwh * dt),
        "charging": float(np.sum(price[:, None] * pb) * dt),
        "degradation": float(np.sum(pb_abs @ spec.degradation_cost_per_mwh) * dt),
    }
    if spec.curtail_pv.size:
        parts["curtailment"] = float(np.sum(pg[:, g:] @ cost[g:]) * dt)
    return parts


def _per_node(mult: np.ndarray, load: np.ndarray) -> np.ndarray:
    m = np.asarray(mult, dtype=float)
    base = np.asarray(load, dtype=float)
    if m.ndim == 2 and m.shape[1] < base.size:  # the network's nodes: declared rows have no load
        m = np.pad(m, ((0, 0), (0, base.size - m.shape[1])))
    return m * base[None, :] if m.ndim == 2 else np.outer(m, base)
