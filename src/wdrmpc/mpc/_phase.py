"""Stage 2 on an unbalanced three-phase feeder: LinDist3Flow as sensitivity rows.

The single-phase LP writes its voltages by the LinDistFlow recursion on a (reduced)
tree, one scalar impedance per line. LinDist3Flow couples the phases of a line by a
``3 x 3`` block, so no scalar tree reproduces it. A three-phase spec therefore carries
a :class:`PhaseSpec` and the LP states each kept voltage directly as a row of the
sensitivities,

    v_k = v_const_k(t) + sum_g (Mr[k, g] pg_g + Mx[k, g] qg_g) - sum_s Mr[k, s] pb_s,
    m_k = sum_a Mr[k, a] alpha_a,

through the same :meth:`~wdrmpc.mpc.Stage2Spec.sensitivity_to` columns the DR rows, the
screening of voltage rows and the evaluation read (docs/network.md, "Three-phase feeders
in stage 2"). :class:`~wdrmpc.mpc.PhaseGrid` (the grid model) gives the LP one voltage
column per key node (:func:`star_tree`: the root and the keys, no lines between them)
and no flow rows or columns; :func:`add_sensitivity_entries` writes the coupling.

Nodes of a three-phase spec: the feeder's phase nodes (node 0 phase a of the source
bus; its other phases are non-root nodes held at the source voltage), then one
*balanced injection node* per bus that hosts a device on all three phases (the grid's own
nodes, :attr:`PhaseSpec.readout` plus :attr:`PhaseSpec.offset` of the phase voltages),
then the rows the network families declare (the ``voltage_unbalance`` family's three per
three-phase bus, linear in the phase voltages; :func:`~wdrmpc.mpc.place_rows`). A
balanced injection node injects a third of its power into each phase
(:attr:`PhaseSpec.spread`) and reads the mean of the bus's phase voltages, which lies
within the limits whenever the phases do, so its rows never bind and the screening
leaves them out.

Voltage: ``w = |V|^2`` is linear in the injections (LinDist3Flow); the magnitude is its
tangent at each node's magnitude ``v_ref`` at the feeder's base load,
``v = v_ref + (w - v_ref^2) / (2 v_ref)`` (FORMULATION section 10 linearises at 1 p.u.;
the tangent at the operating point is exact there and second order elsewhere), so the
whole model stays affine in the injections as the single-phase one is.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from wdrmpc.mpc._lp import Triplets
from wdrmpc.mpc._rows import ReducedTree

if TYPE_CHECKING:
    from wdrmpc.mpc._grid import Sensitivities
    from wdrmpc.network import LinDist3Flow, PhaseNetwork

__all__ = ["PhaseSpec", "add_sensitivity_entries", "phase_element", "phase_voltages",
           "star_tree"]

_OPERATORS: weakref.WeakKeyDictionary[PhaseNetwork, LinDist3Flow] = weakref.WeakKeyDictionary()


@dataclass(frozen=True, eq=False)
class PhaseSpec:
    """What a stage-2 spec on a three-phase feeder adds (module docstring).

    ``network`` the :class:`~wdrmpc.network.PhaseNetwork`; ``spread`` ``(P, n)`` the
    per-phase injection (MW) of a unit injection at each of the grid's ``n`` nodes
    (identity on the ``P`` phase nodes, a third on each phase for a balanced injection
    node); ``readout`` ``(n, P)`` and ``offset`` ``(n,)`` each node's value from the phase
    voltages; ``v_ref`` ``(P,)`` the magnitudes the voltage is linearised at;
    ``mw_per_pu`` the network's per-phase power base in MW; ``names`` each node's name
    (``"bus.phase"`` as OpenDSS names them, ``"bus.abc"`` for a balanced injection node);
    ``model`` a LinDist3Flow that replaces the balanced one (an operating point's).
    """

    network: PhaseNetwork
    spread: sp.csr_matrix
    readout: sp.csr_matrix
    offset: np.ndarray
    v_ref: np.ndarray
    mw_per_pu: float
    names: tuple[str, ...] = ()
    #: the LinDist3Flow to use instead of the balanced one of :attr:`network` (a period's
    #: model at its operating point, ``grid.linearise_at = "operating-point"``)
    model: LinDist3Flow | None = None

    @property
    def n_phase_nodes(self) -> int:
        return int(self.spread.shape[0])

    def operator(self) -> LinDist3Flow:
        """The factorised LinDist3Flow of :attr:`network` (cached per network), or
        :attr:`model` where set."""
        if self.model is not None:
            return self.model
        op = _OPERATORS.get(self.network)
        if op is None:
            from wdrmpc.network import LinDist3Flow

            op = _OPERATORS[self.network] = LinDist3Flow(self.network)
        return op

    def magnitudes(self, w: np.ndarray) -> np.ndarray:
        """The linearised magnitude of squared voltages ``w`` (``(..., P)``)."""
        out: np.ndarray = self.v_ref + (w - self.v_ref**2) / (2.0 * self.v_ref)
        return out


def phase_voltages(ph: PhaseSpec, p_inj_mw: np.ndarray, q_inj_mvar: np.ndarray
                   ) -> np.ndarray:
    """``(H, n)`` readings of the grid's nodes for net injections ``(H, n)`` there (MW,
    MVAr)."""
    p = np.asarray(p_inj_mw, dtype=float)
    q = np.asarray(q_inj_mvar, dtype=float)
    scale = 1.0 / ph.mw_per_pu
    w = ph.operator().squared((ph.spread @ p.T).T * scale, (ph.spread @ q.T).T * scale)
    out: np.ndarray = (ph.readout @ ph.magnitudes(w).T).T + ph.offset
    return out


def star_tree(keys: np.ndarray) -> ReducedTree:
    """The LP's voltage nodes on a three-phase feeder: the root, then every key node (as
    the root's child, with no line: the LP has no flows there, and the voltages come
    from :func:`add_sensitivity_entries`)."""
    nodes = np.r_[0, np.unique(np.asarray(keys, dtype=np.int64))]
    nodes = nodes[np.r_[True, nodes[1:] != 0]]
    n = nodes.size
    return ReducedTree(nodes=nodes, parent=np.r_[-1, np.zeros(n - 1, dtype=np.int64)],
                       r=np.zeros(n), x=np.zeros(n))


def add_sensitivity_entries(
    trip: Triplets, spec: Sensitivities, tree: ReducedTree, *, volt_rows: np.ndarray,
    m_rows: np.ndarray | None, pg: np.ndarray, qg: np.ndarray, pb: np.ndarray,
    alpha: np.ndarray,
) -> None:
    """The coupling of one step's voltage (and ``m``) rows of the star tree's nodes to the
    decisions, ``-M`` on ``pg, qg, alpha`` and ``+M`` on ``pb`` (module docstring)."""
    nodes = tree.nodes[1:]

    def add(rows: np.ndarray, cols: np.ndarray, m: np.ndarray, sign: float) -> None:
        r, c = np.nonzero(m)
        trip.add(rows[r], cols[c], sign * m[r, c])

    add(volt_rows, pg, spec.sensitivity_to(spec.unit_nodes)[nodes], -1.0)
    add(volt_rows, qg, spec.sensitivity_to(spec.unit_nodes, reactive=True)[nodes], -1.0)
    add(volt_rows, pb, spec.sensitivity_to(spec.station_nodes)[nodes], 1.0)
    if m_rows is not None:
        add(m_rows, alpha, spec.sensitivity_to(spec.rule_nodes)[nodes], -1.0)


def phase_element(ph: PhaseSpec, node: int) -> str:
    """The element one of the grid's nodes is, in words: its phase (``"phase c of
    bus"``) or a balanced injection node (``"phase mean of bus"``)."""
    name = ph.names[node] if node < len(ph.names) else ""
    suffix = name.rpartition(".")[2]
    phase = {"1": "a", "2": "b", "3": "c"}.get(suffix, "mean")
    return f"phase {phase} of bus"
