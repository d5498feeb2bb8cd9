"""LinDist3Flow's branch-phase flows as linear maps of a phase grid's injections, for the
rows the ``thermal`` family declares on a three-phase feeder
(:class:`~wdrmpc.families.PhaseBranches`, docs/network.md "Thermal ratings").

With the network's flow spread ``U`` (its ``up``: 1 on a line, ``e^{-+j30} / sqrt3`` on the
two primary phases behind a delta-wye transformer) the complex flows into the phase nodes
are ``F = X c``, ``X = (I - U)^{-1}``, ``c = -(p + jq)`` the per-unit consumption
(FORMULATION section 10; :meth:`~wdrmpc.network.LinDist3Flow.flows`). So per rated node
``k``

    P_k = -Re(X_k) p + Im(X_k) q,      Q_k = -Im(X_k) p - Re(X_k) q,

``X_k`` row ``k`` of ``X``, found by triangular solves with ``(I - U)^T`` (a block of rows
at a time, kept sparse: on a line a row is 1 on the node's subtree of the same phase).
The grid's nodes inject through the spec's ``spread`` (a balanced node a third on each
phase), and MW over the per-phase base cancels the per-unit scaling: the maps are MW per
MW.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from wdrmpc.families import PhaseBranches

if TYPE_CHECKING:
    from wdrmpc.network import PhaseNetwork

__all__ = ["phase_branches"]

_LETTER = {1: "a", 2: "b", 3: "c"}
#: Rows of ``X`` per triangular solve (dense ``(n, _BLOCK)`` work array).
_BLOCK = 256
#: The rows of ``X`` found per network and set of rows (a run builds its spec several
#: times: the joint planner's folds, the pre-flight check)
_CACHE: weakref.WeakKeyDictionary[PhaseNetwork, dict[bytes, sp.csr_matrix]] = (
    weakref.WeakKeyDictionary())


def phase_branches(net: PhaseNetwork, spread: sp.csr_matrix) -> PhaseBranches:
    """The non-source phase nodes' branch phases of ``net`` with their ratings and their
    flow maps over the grid's nodes (``spread`` ``(P, n)``: the phase injection of a unit
    injection at each grid node)."""
    node = np.flatnonzero(np.asarray(net.parent) >= 0).astype(np.int64)
    nan = np.full(net.n_nodes, np.nan)
    amps = nan if net.rating_amps is None else np.asarray(net.rating_amps, dtype=float)
    kva = nan if net.rating_kva is None else np.asarray(net.rating_kva, dtype=float)
    kv = np.asarray(net.kv_base_ln, dtype=float)[np.asarray(net.node_bus)]
    names = net.node_names()
    words = tuple(f"phase {_phase_word(net, int(k), names[k])} of the branch to bus"
                  for k in node)
    spread = sp.csr_matrix(spread)

    def flows(at: np.ndarray) -> tuple[sp.csr_array, sp.csr_array, sp.csr_array,
                                        sp.csr_array]:
        x = _flow_rows(net, node[np.asarray(at, dtype=np.int64)])  # (M, P) complex
        re, im = sp.csr_matrix(x.real), sp.csr_matrix(x.imag)
        pp, pq = -(re @ spread), im @ spread
        qp, qq = -(im @ spread), -(re @ spread)
        out = tuple(sp.csr_array(m) for m in (pp, pq, qp, qq))
        for m in out:
            m.eliminate_zeros()
        return out[0], out[1], out[2], out[3]

    return PhaseBranches(node=node, line_amps=amps[node], trafo_kva=kva[node], kv_ln=kv[node],
                         words=words, flows=flows)


def _phase_word(net: PhaseNetwork, k: int, name: str) -> str:
    """A node's phase as a user reads it (``a``; a split-phase half by its number)."""
    if int(net.node_half[k]):
        return name.rpartition(".")[2]
    return _LETTER[int(net.node_phase[k])]


def _flow_rows(net: PhaseNetwork, rows: np.ndarray) -> sp.csr_matrix:
    """``(len(rows), P)`` rows of ``X = (I - U)^{-1}`` (sparse, complex where the spread
    is; cached per network)."""
    known = _CACHE.setdefault(net, {})
    key = np.asarray(rows, dtype=np.int64).tobytes()
    if key not in known:
        known[key] = _solve_rows(net, np.asarray(rows, dtype=np.int64))
    return known[key]


def _solve_rows(net: PhaseNetwork, rows: np.ndarray) -> sp.csr_matrix:
    """:func:`_flow_rows` by triangular solves."""
    n = net.n_nodes
    up = sp.csc_matrix(net.up)
    real = not np.any(np.asarray(up.data).imag)
    u = up.real if real else up
    lu = splu((sp.identity(n, format="csc", dtype=u.dtype) - u).T.tocsc(),
              permc_spec="NATURAL")
    blocks = []
    for a in range(0, rows.size, _BLOCK):
        at = rows[a:a + _BLOCK]
        e = np.zeros((n, at.size), dtype=u.dtype)
        e[at, np.arange(at.size)] = 1.0
        y = lu.solve(e)  # (n, b): columns of X^T, rows of X
        y[np.abs(y) < 1e-12] = 0.0
        blocks.append(sp.csr_matrix(y.T))
    if not blocks:
        return sp.csr_matrix((0, n), dtype=u.dtype)
    out: sp.csr_matrix = sp.vstack(blocks, format="csr")
    return out
