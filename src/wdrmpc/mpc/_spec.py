"""Everything the stage-2 problem needs, as one immutable value."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from wdrmpc.mpc._phase import PhaseSpec

__all__ = ["Stage2Spec"]


@dataclass(frozen=True, kw_only=True)
class Stage2Spec:
    """Data of the stage-2 problem over absolute slots ``0..H-1``.

    Node indices are 0-based positions in the network (root = 0). Powers in MW and
    MVAr, energies in MWh, voltages in p.u., money in $.
    """

    parent: np.ndarray
    r_pu: np.ndarray
    x_pu: np.ndarray
    base_mva: float
    v0_pu: float
    v_min_pu: float
    v_max_pu: float
    p_load_mw: np.ndarray
    q_load_mvar: np.ndarray
    gen_nodes: np.ndarray
    gen_p_min_mw: np.ndarray
    gen_p_max_mw: np.ndarray
    gen_q_min_mvar: np.ndarray
    gen_q_max_mvar: np.ndarray
    gen_cost_per_mwh: np.ndarray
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
    z_lo: np.ndarray
    z_hi: np.ndarray
    v_lo: np.ndarray
    v_hi: np.ndarray
    soft_penalty: float = 1.0e5
    #: Columns of the LinDistFlow sensitivity for the nodes ``sensitivity_nodes`` (sorted,
    #: unique; every DG, PV, station and rule node): ``(n, C)`` p.u. per MW (``m_r``) and
    #: per MVAr (``m_x``). Never the ``n x n`` matrix (240 MB at 5,477 nodes).
    sensitivity_nodes: np.ndarray
    sensitivity_pu_per_mw: np.ndarray
    sensitivity_x_pu_per_mvar: np.ndarray
    v_margin_pu: float = 0.0
    bus_ids: np.ndarray | None = None
    #: Per-slot substation import bounds (H,) replacing the static ones: the limits
    #: less the tube of the battery feedback ``sum_k K e_k`` that the import balances.
    p0_lo_mw: np.ndarray | None = None
    p0_hi_mw: np.ndarray | None = None
    #: Per-slot voltage row bounds (H, L) of the non-root nodes replacing
    #: ``v_plan_{min,max}_pu`` (joint target: less the feedback's voltage effect).
    v_row_lo_pu: np.ndarray | None = None
    v_row_hi_pu: np.ndarray | None = None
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
    #: A three-phase feeder (:class:`~wdrmpc.mpc.PhaseSpec`): the nodes are its phase
    #: nodes and balanced injection nodes, the sensitivities LinDist3Flow's, and the LP
    #: writes its voltages as sensitivity rows; None: a single-phase tree (LinDistFlow)
    phases: PhaseSpec | None = None

    @property
    def row_nodes(self) -> np.ndarray:
        """The nodes with voltage rows (:attr:`voltage_rows`, default every non-root node)."""
        if self.voltage_rows is None:
            return np.arange(1, self.n_nodes, dtype=np.int64)
        return np.asarray(self.voltage_rows, dtype=np.int64)

    def bus_of(self, node: int) -> int:
        """The case bus number of node index ``node`` (the index itself without bus ids)."""
        return int(self.bus_ids[node]) if self.bus_ids is not None else int(node)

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
        return int(self.parent.size)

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
            return np.concatenate([self.gen_nodes, [0]]).astype(np.int64)
        return np.asarray(self.gen_nodes, dtype=np.int64)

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


def _per_node(mult: np.ndarray, load: np.ndarray) -> np.ndarray:
    m = np.asarray(mult, dtype=float)
    base = np.asarray(load, dtype=float)
    return m * base[None, :] if m.ndim == 2 else np.outer(m, base)
