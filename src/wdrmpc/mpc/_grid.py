"""The grid model a stage-2 problem stands on: one protocol, two implementations.

:class:`GridModel` is what the problem builder, the LP, the evaluation and the outputs read
of a grid: its nodes and their names, which nodes are voltages, the linear map from nodal
injections to voltages, and how the LP writes its voltage rows; after the grid's own
nodes come the rows the network families declare (:mod:`wdrmpc.mpc._family_rows`), which
both implementations read alike. Neither implementation pretends to be the other:

* :class:`TreeGrid`, LinDistFlow on a radial single-phase tree (FORMULATION section 3):
  the LP writes the voltages of the units and the row nodes by the flow recursion on
  their :func:`~wdrmpc.mpc.reduced_tree`;
* :class:`PhaseGrid`, LinDist3Flow on an unbalanced phase network (FORMULATION section 10,
  :class:`~wdrmpc.mpc.PhaseSpec`): the LP has no flows; each kept node's voltage row is
  ``v = v_const + M [pg; qg; -pb]``, its sensitivity row (phases couple with either sign).

Units are the same on both: powers in MW and MVAr, voltages in p.u.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from wdrmpc.config import bus_key
from wdrmpc.families import Readout
from wdrmpc.mpc._family_rows import row_at, row_names, row_readings, row_words
from wdrmpc.mpc._phase import PhaseSpec, add_sensitivity_entries, phase_element, star_tree
from wdrmpc.mpc._phase import phase_voltages as _phase_voltages
from wdrmpc.mpc._rows import ReducedTree, reduced_tree
from wdrmpc.network import (
    breadth_first,
    cumulative_impedance,
    path_matrix_from_parent,
    tree_voltages,
)

if TYPE_CHECKING:
    from wdrmpc.mpc._lp import Triplets
    from wdrmpc.network import Network

__all__ = ["HIGHS_OPTIONS_PHASE", "GridModel", "PhaseGrid", "TreeGrid"]

#: HiGHS options of a LinDist3Flow problem on top of the model's: HiGHS scales the matrix by
#: each row's and column's largest entry instead of its own choice (equilibration). Its warm
#: re-solves after a period's reload then take about a fifth of the iterations (ieee123: 93
#: against 434, median over 11 periods) and 1.7x less time (docs/performance.md,
#: benchmarks/bench_stage2.py); LinDistFlow keeps the default, where the two are within noise.
HIGHS_OPTIONS_PHASE: dict[str, bool | int | float | str] = {"simplex_scale_strategy": 4}


class GridModel(Protocol):
    """What the stage-2 problem, its LP and its evaluation read of the grid."""

    @property
    def name(self) -> str:
        """The linear power flow: ``"LinDistFlow"`` or ``"LinDist3Flow"``."""
        ...

    @property
    def n_nodes(self) -> int:
        """Nodes of the problem, the root (the substation or source) first."""
        ...

    @property
    def node_names(self) -> np.ndarray:
        """Each node as a user names it (a bus number; ``"bus.phase"`` on phases)."""
        ...

    @property
    def n_base(self) -> int:
        """The grid's own nodes; the rows the network families declare follow them."""
        ...

    @property
    def voltage_nodes(self) -> np.ndarray:
        """The nodes that are a voltage magnitude of a bus or a phase."""
        ...

    @property
    def signed(self) -> bool:
        """Whether a sensitivity may be negative (an injection lowering a voltage)."""
        ...

    @property
    def flows(self) -> bool:
        """Whether the LP writes voltages by the flow recursion on :meth:`lp_nodes`."""
        ...

    @property
    def highs_options(self) -> dict[str, bool | int | float | str]:
        """HiGHS options this grid's LP solves best with (on top of the model's)."""
        ...

    @property
    def phases(self) -> PhaseSpec | None:
        """The LinDist3Flow data of a phase network (the OpenDSS AC check reads it)."""
        ...

    @property
    def readouts(self) -> tuple[Readout, ...]:
        """The rows the network families declare (:func:`~wdrmpc.mpc.place_rows`), spec
        nodes after the grid's own (:class:`~wdrmpc.families.Readout`)."""
        ...

    def bus_label(self, node: int) -> int | str:
        """The bus of ``node`` as a user names it: its number, or its name."""
        ...

    def element(self, node: int) -> str:
        """What a voltage row's node is, in words (``"bus"``, ``"phase a of bus"``)."""
        ...

    def voltages(self, p_inj_mw: np.ndarray, q_inj_mvar: np.ndarray, v0: float
                 ) -> np.ndarray:
        """``(H, n)`` readings of every spec node (the grid's voltages, then the declared
        rows') of net injections ``(H, n)`` (MW, MVAr) at source ``v0``."""
        ...

    def lp_nodes(self, keys: np.ndarray) -> ReducedTree:
        """The nodes the LP gives voltage columns: the root first, then the ``keys``
        (and on a tree the branch points between them, with the paths' impedances)."""
        ...

    def add_voltage_entries(self, trip: Triplets, sens: Sensitivities, tree: ReducedTree, *,
                            c: Block, r: Block, uses_m: bool, v0: float) -> None:
        """The decisions' entries of one step's voltage (and ``m``) rows, ``c(name)`` and
        ``r(name)`` the step's columns and rows of a group (:class:`~wdrmpc.mpc.Stage2Model`:
        ``v - v_parent`` (and ``m - m_parent``) are written there)."""
        ...

    def path_resistance_ohm(self) -> np.ndarray:
        """Per voltage node: the resistance of its path to the root (ohm), for plots."""
        ...


#: The columns (or rows) of a named group in one step block of the LP.
Block = Callable[[str], np.ndarray]


class Sensitivities(Protocol):
    """The units and sensitivity columns a spec holds
    (:meth:`~wdrmpc.mpc.Stage2Spec.sensitivity_to`)."""

    @property
    def unit_nodes(self) -> np.ndarray: ...
    @property
    def station_nodes(self) -> np.ndarray: ...
    @property
    def rule_nodes(self) -> np.ndarray: ...

    def sensitivity_to(self, nodes: np.ndarray, *, reactive: bool = False) -> np.ndarray: ...


_NONE = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class TreeGrid:
    """LinDistFlow on a radial tree: node 0 the root, ``parent``, ``r_pu``, ``x_pu`` per
    node (its line from the parent), ``base_mva``, the case's ``bus_ids`` and the lines'
    resistance ``r_ohm`` (plots).

    ``readouts``: the rows the network families declare (the ``thermal`` family's branch
    flows, :func:`~wdrmpc.mpc.place_rows`), spec nodes after the network's ``n_base``
    nodes. Each is affine in the injections with either sign; the LP writes it as a
    sensitivity row (as on a phase grid) beside the flow recursion of the voltages, and
    it injects nothing.
    """

    parent: np.ndarray
    r_pu: np.ndarray
    x_pu: np.ndarray
    base_mva: float
    bus_ids: np.ndarray
    r_ohm: np.ndarray | None = None
    readouts: tuple[Readout, ...] = ()
    name: str = "LinDistFlow"
    flows: bool = True
    highs_options: dict[str, bool | int | float | str] = field(default_factory=dict)
    phases: None = None

    @classmethod
    def from_network(cls, net: Network, readouts: tuple[Readout, ...] = ()) -> TreeGrid:
        """A single-phase :class:`~wdrmpc.network.Network`'s grid model, with the rows the
        network families declare on it (:func:`~wdrmpc.mpc.place_rows`)."""
        return cls(parent=np.asarray(net.parent), r_pu=np.asarray(net.r),
                   x_pu=np.asarray(net.x), base_mva=float(net.base_mva),
                   bus_ids=np.asarray(net.bus_ids), r_ohm=np.asarray(net.r_ohm),
                   readouts=readouts)

    @property
    def n_base(self) -> int:
        """The network's nodes (the voltages); the declared rows follow them."""
        return int(self.parent.size)

    @property
    def n_nodes(self) -> int:
        return self.n_base + sum(r.size for r in self.readouts)

    @property
    def signed(self) -> bool:
        """A voltage's sensitivities are >= 0 on a tree; a declared row's have either sign."""
        return bool(self.readouts)

    @property
    def node_names(self) -> np.ndarray:
        """The bus numbers; a declared row is named by its element's bus."""
        return np.concatenate([np.asarray(self.bus_ids),
                               *row_names(self.readouts, np.asarray(self.bus_ids))])

    @property
    def voltage_nodes(self) -> np.ndarray:
        return np.arange(self.n_base, dtype=np.int64)

    def bus_label(self, node: int) -> int | str:
        at = row_at(self.readouts, node)
        if at is not None:
            ro, i = at
            node = int(ro.element_node[ro.element[i]])
        return int(self.bus_ids[node])

    def element(self, node: int) -> str:
        at = row_at(self.readouts, node)
        return "bus" if at is None else row_words(*at)

    def voltages(self, p_inj_mw: np.ndarray, q_inj_mvar: np.ndarray, v0: float
                 ) -> np.ndarray:
        """The voltages of the network's nodes, then the declared rows' readings."""
        p = np.asarray(p_inj_mw, dtype=float)[..., :self.n_base]
        q = np.asarray(q_inj_mvar, dtype=float)[..., :self.n_base]
        v = tree_voltages(path_matrix_from_parent(self.parent), self.r_pu, self.x_pu,
                          self.base_mva, p, q, v0)
        if not self.readouts:
            return v
        return np.concatenate([v, row_readings(self.readouts, v, p, q)], axis=-1)

    def lp_nodes(self, keys: np.ndarray) -> ReducedTree:
        """The reduced tree of the keys among the network's nodes; the readout keys hang
        from the root without a line (their rows are sensitivity rows)."""
        keys = np.asarray(keys, dtype=np.int64)
        tree = reduced_tree(self.parent, self.r_pu, self.x_pu, keys[keys < self.n_base])
        extra = np.unique(keys[keys >= self.n_base])
        if extra.size == 0:
            return tree
        k = extra.size
        return ReducedTree(nodes=np.r_[tree.nodes, extra],
                           parent=np.r_[tree.parent, np.zeros(k, dtype=np.int64)],
                           r=np.r_[tree.r, np.zeros(k)], x=np.r_[tree.x, np.zeros(k)])

    def add_voltage_entries(self, trip: Triplets, sens: Sensitivities, tree: ReducedTree, *,
                            c: Block, r: Block, uses_m: bool, v0: float) -> None:
        """One step's LinDistFlow recursion on the reduced tree. Decision flows:
        ``f_i - sum_children f_c + pg_i - pb_i = 0`` (the fixed injections are in
        ``v_const``), and the voltage rows' ``+ (r_i fp_i + x_i fq_i) / (V0 S)``; the DR
        rows' ``m_j = sum_a M[j, a] alpha_a`` by the same recursion with the shares as
        injections: ``fa_i - sum_children fa_c - alpha_i = 0`` and the ``m`` rows'
        ``- r_i fa_i / (V0 S)`` (``M[j, a] = R(lca(j, a)) / (V0 S)``). A readout row (a
        root child without a line, after the tree's nodes) is ``v = v_const + M [pg; qg;
        -pb]`` and ``m = M[:, rule] alpha``, its sensitivity rows; its flow columns stay 0."""
        inv_v0 = 1.0 / (v0 * self.base_mva)
        tpar = tree.parent[1:]
        inner = tpar > 0  # the parent is a non-root node (a flow and voltage column)
        line = tree.nodes[1:] < self.n_base  # a tree node (not a readout row)
        for kind, flow in (("flow_p", "fp"), ("flow_q", "fq")):
            rows_f, flows = r(kind), c(flow)
            trip.add(rows_f, flows, 1.0)
            trip.add(rows_f[tpar[inner] - 1], flows[inner], -1.0)
        for nodes, kind, gen_col, sign in ((sens.unit_nodes, "flow_p", "pg", 1.0),
                                           (sens.unit_nodes, "flow_q", "qg", 1.0),
                                           (sens.station_nodes, "flow_p", "pb", -1.0)):
            pos = tree.position(nodes)
            at = pos > 0  # a unit at the root moves no voltage
            trip.add(r(kind)[pos[at] - 1], c(gen_col)[at], sign)
        rv = r("volt")
        trip.add(rv[line], c("fp")[line], tree.r[1:][line] * inv_v0)
        trip.add(rv[line], c("fq")[line], tree.x[1:][line] * inv_v0)
        if uses_m:
            ra, fa = r("flow_a"), c("fa")
            trip.add(ra, fa, 1.0)
            trip.add(ra[tpar[inner] - 1], fa[inner], -1.0)
            rule_pos = tree.position(sens.rule_nodes)
            at = rule_pos > 0
            trip.add(ra[rule_pos[at] - 1], c("alpha")[at], -1.0)
            trip.add(r("m_rec")[line], fa[line], -tree.r[1:][line] * inv_v0)
        if not line.all():
            rows = ReducedTree(nodes=np.r_[0, tree.nodes[1:][~line]], parent=_NONE,
                               r=_NONE, x=_NONE)
            add_sensitivity_entries(trip, sens, rows, volt_rows=rv[~line],
                                    m_rows=r("m_rec")[~line] if uses_m else None,
                                    pg=c("pg"), qg=c("qg"), pb=c("pb"), alpha=c("alpha"))

    def path_resistance_ohm(self) -> np.ndarray:
        r = np.zeros(self.n_base) if self.r_ohm is None else np.asarray(self.r_ohm, float)
        order = breadth_first(self.parent)[1]  # a node's index need not follow its parent's
        return cumulative_impedance(self.parent, r, np.zeros(self.n_base), order)[0]


@dataclass(frozen=True, eq=False)
class PhaseGrid:
    """LinDist3Flow on a phase network: the grid's own nodes are its phase nodes and
    balanced injection nodes (:class:`~wdrmpc.mpc.PhaseSpec`, the operator and the
    readout); ``readouts`` the rows the network families declare on it (the
    ``voltage_unbalance`` family's, :func:`~wdrmpc.mpc.place_rows`), spec nodes after
    them."""

    phases: PhaseSpec
    readouts: tuple[Readout, ...] = ()
    name: str = "LinDist3Flow"
    signed: bool = True
    flows: bool = False
    highs_options: dict[str, bool | int | float | str] = field(
        default_factory=lambda: dict(HIGHS_OPTIONS_PHASE))

    @property
    def n_base(self) -> int:
        return int(self.phases.readout.shape[0])

    @property
    def n_nodes(self) -> int:
        return self.n_base + sum(r.size for r in self.readouts)

    @property
    def node_names(self) -> np.ndarray:
        base = np.asarray(self.phases.names)
        return np.concatenate([base, *row_names(self.readouts, base)])

    @property
    def voltage_nodes(self) -> np.ndarray:
        return np.arange(self.phases.n_phase_nodes, dtype=np.int64)

    def bus_label(self, node: int) -> int | str:
        at = row_at(self.readouts, node)
        if at is not None:
            ro, i = at
            node = int(ro.element_node[ro.element[i]])
        return bus_key(self.phases.names[node].rpartition(".")[0])

    def element(self, node: int) -> str:
        at = row_at(self.readouts, node)
        return phase_element(self.phases, node) if at is None else row_words(*at)

    def voltages(self, p_inj_mw: np.ndarray, q_inj_mvar: np.ndarray, v0: float
                 ) -> np.ndarray:
        """The source's voltages are the feeder's own (``v0`` is not read)."""
        n = self.n_base
        p = np.asarray(p_inj_mw, dtype=float)[..., :n]
        q = np.asarray(q_inj_mvar, dtype=float)[..., :n]
        v = _phase_voltages(self.phases, p, q)
        if not self.readouts:
            return v
        return np.concatenate([v, row_readings(self.readouts, v, p, q)], axis=-1)

    def lp_nodes(self, keys: np.ndarray) -> ReducedTree:
        return star_tree(keys)

    def add_voltage_entries(self, trip: Triplets, sens: Sensitivities, tree: ReducedTree, *,
                            c: Block, r: Block, uses_m: bool, v0: float) -> None:
        """``-M`` on ``pg, qg, alpha`` and ``+M`` on ``pb`` in one step's voltage (and
        ``m``) rows: the LP has no flows on a phase grid."""
        add_sensitivity_entries(trip, sens, tree, volt_rows=r("volt"),
                                m_rows=r("m_rec") if uses_m else None, pg=c("pg"),
                                qg=c("qg"), pb=c("pb"), alpha=c("alpha"))

    def path_resistance_ohm(self) -> np.ndarray:
        """Per phase node: the self resistance of its phase's path to the source (ohm at
        each bus's line-to-neutral base)."""
        net = self.phases.network
        r_pu = -0.5 * np.asarray(net.m_p.diagonal())  # M_P's diagonal is -2 r_pp
        kv = np.asarray(net.kv_base_ln)[np.asarray(net.node_bus)]
        r = r_pu * kv**2 * 1e3 / net.base_kva_phase
        out = np.zeros(net.n_nodes)
        for k in range(net.n_nodes):  # breadth-first: parents come first
            if net.parent[k] >= 0:
                out[k] = out[net.parent[k]] + r[k]
        return out
