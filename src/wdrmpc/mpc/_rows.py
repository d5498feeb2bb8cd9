"""Which voltage limits get rows in the stage-2 LP: screening and dominance, both exact.

A distribution system has thousands of nodes but only a few whose voltage can reach a
limit. Two exact reductions pick the rows (FORMULATION section 4 rows, per non-root node
``k`` and slot ``t``: ``v_k + u_k <= v_max`` and ``v_k - d_k >= v_min`` with the DR-CVaR
margins ``u_k, d_k``):

* **Screening.** With injections ``p`` the LinDistFlow voltage is
  ``v_k = v_const_k(t) + M_r[k, G] p_g + M_x[k, G] q_g - M_r[k, S] p_b`` (DGs ``G``,
  stations ``S``; ``M >= 0`` on a tree with ``r, x >= 0``), so over every decision within
  its bounds ``v_k`` lies in ``[v_const + M_r p_min + M_x q_min - M_r[k, S] p_b_max,
  v_const + M_r p_max + M_x q_max - M_r[k, S] p_b_min]``. Every margin the LP can ask
  for is at most a cap ``cap_k(t)`` (``cap``): the Lipschitz bound ``CVaR_emp + eps
  ||c||_inf / (1 - beta)`` at the ends of the interval of ``m_k = M[k, rule] alpha``
  (it is convex in ``m_k``, so that is its maximum over every alpha) for the Lipschitz
  reformulations, whose margin it is; the smaller of that and the support's worst case
  ``max_{xi in box} c_k^T xi`` for the exact one (both bound the exact worst case);
  the support's worst case alone under a joint target, whose rows carry levels of their
  own (a row left out can then not be violated by any error in the support at all). A
  side whose interval plus cap stays inside its limit in every slot cannot bind: it
  gets no row, and the LP's optimum is unchanged (tested against the full model).
* **Dominance.** Nodes with identical rows of ``[M_r[:, G ∪ S ∪ PV], M_x[:, G]]`` have
  identical margins and move together with every decision and every error: their
  voltages differ by a constant per slot (the loads between them). Of such a group only
  the node nearest to the limit in some slot can bind first; the others' violation
  events lie inside its event, so they need neither a row nor a share of a joint
  target's budget.

The screen is per slot and side too: a kept node's side that cannot bind in a slot gets,
in that slot, a free row and free cut rows (slope 0), so the ring's blocks change few
matrix entries from period to period.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from wdrmpc.dro import lipschitz_levels
from wdrmpc.mpc._spec import Stage2Spec
from wdrmpc.network import (
    breadth_first,
    cumulative_impedance,
)

__all__ = ["MarginCap", "ScreenedRows", "constant_voltages", "decision_voltage_range",
           "voltage_rows"]

#: A side is screened out only when it stays this far (p.u.) inside its limit.
SCREEN_TOL_PU = 1e-6


@dataclass(frozen=True)
class ScreenedRows:
    """The kept voltage rows and what was left out.

    ``nodes`` (K,) the nodes (non-root indices into the network) that keep rows;
    ``n_candidates`` the non-root nodes considered; ``n_groups`` their distinct
    sensitivity rows; ``n_screened`` nodes left out because neither side can bind;
    ``n_dominated`` nodes left out because another node of their group binds first.
    """

    nodes: np.ndarray
    n_candidates: int
    n_groups: int
    n_screened: int
    n_dominated: int
    n_upper: int = 0
    n_lower: int = 0
    #: (H, 2, K) whether the upper (0) and lower (1) side of each kept node can bind in
    #: each slot
    sides: np.ndarray | None = None

    def summary(self) -> dict[str, int]:
        return {"rows": int(self.nodes.size), "candidates": self.n_candidates,
                "groups": self.n_groups, "screened": self.n_screened,
                "dominated": self.n_dominated, "upper_can_bind": self.n_upper,
                "lower_can_bind": self.n_lower}


def constant_voltages(spec: Stage2Spec) -> np.ndarray:
    """``(H, n)`` LinDistFlow voltages of the fixed injections alone (loads, shunts, the
    predicted charging demand and the PV forecast), every decision at zero."""
    p_rhs, q_rhs = balance_loads(spec)
    return spec.grid.voltages(-p_rhs, -q_rhs, spec.v0_pu)


def balance_loads(spec: Stage2Spec) -> tuple[np.ndarray, np.ndarray]:
    """``(H, n)`` fixed net consumption per node: loads and shunts, plus the predicted
    charging demand, less the PV forecast (MW), and the reactive part (MVAr)."""
    p = np.array(spec.load_p_mw, dtype=float)
    q = np.array(spec.load_q_mvar, dtype=float)
    if spec.shunt_p_mw is not None:
        p += spec.shunt_p_mw[None, :]
    if spec.shunt_q_mvar is not None:
        q += spec.shunt_q_mvar[None, :]
    if spec.station_nodes.size:
        np.add.at(p.T, spec.station_nodes, np.asarray(spec.ev_demand_pred_mw).T)
    if spec.pv_nodes.size:
        np.subtract.at(p.T, spec.pv_nodes, np.asarray(spec.pv_forecast_mw).T)
    return p, q


def decision_voltage_range(spec: Stage2Spec, v_const: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray]:
    """``(H, n)`` lowest and highest nominal voltage any decision within its bounds gives."""
    vc = constant_voltages(spec) if v_const is None else v_const
    mr_g = spec.sensitivity_to(spec.unit_nodes)
    mx_g = spec.sensitivity_to(spec.unit_nodes, reactive=True)
    mr_s = spec.sensitivity_to(spec.station_nodes)
    if spec.grid.signed:  # LinDist3Flow couples phases with either sign
        return _signed_range(vc, spec, mr_g, mx_g, mr_s)
    hi = vc + (mr_g @ spec.unit_p_max_mw + mx_g @ spec.unit_q_max_mvar)[None, :]
    lo = vc + (mr_g @ spec.unit_p_min_mw + mx_g @ spec.unit_q_min_mvar)[None, :]
    if spec.station_nodes.size:  # a station draws p_b: more charging, lower voltage
        hi = hi - np.asarray(spec.pb_lo_mw) @ mr_s.T
        lo = lo - np.asarray(spec.pb_hi_mw) @ mr_s.T
    return lo, hi


def _signed_range(vc: np.ndarray, spec: Stage2Spec, mr_g: np.ndarray, mx_g: np.ndarray,
                  mr_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`decision_voltage_range` for sensitivities of either sign (three phases: an
    injection on one phase can lower another's voltage)."""
    lo = vc.copy()
    hi = vc.copy()
    for m, d_lo, d_hi in ((mr_g, spec.unit_p_min_mw, spec.unit_p_max_mw),
                          (mx_g, spec.unit_q_min_mvar, spec.unit_q_max_mvar)):
        pos, neg = np.maximum(m, 0.0), np.minimum(m, 0.0)
        hi += (pos @ d_hi + neg @ d_lo)[None, :]
        lo += (pos @ d_lo + neg @ d_hi)[None, :]
    if spec.station_nodes.size:  # v -= M_s pb, pb in [v_lo(t), v_hi(t)]
        pos, neg = np.maximum(mr_s, 0.0), np.minimum(mr_s, 0.0)
        b_lo, b_hi = np.asarray(spec.pb_lo_mw), np.asarray(spec.pb_hi_mw)
        hi -= b_lo @ pos.T + b_hi @ neg.T
        lo -= b_hi @ pos.T + b_lo @ neg.T
    return lo, hi


class MarginCap(Enum):
    """The margin cap :func:`voltage_rows` screens with (module docstring)."""

    ROBUST = "robust"  # the support's worst case (a joint target's rows)
    LIPSCHITZ = "lipschitz"  # the Lipschitz bound (the Lipschitz reformulations)
    EXACT = "exact"  # the smaller of the two (the exact reformulation)
    NONE = "none"  # zero: no DR rows (the deterministic reference)


def _margin_caps(
    spec: Stage2Spec, nodes: np.ndarray, support: tuple[np.ndarray, np.ndarray],
    samples: np.ndarray | None, beta: float, epsilon: float, cap: MarginCap,
) -> tuple[np.ndarray, np.ndarray]:
    """``(H, len(nodes))`` upper bounds of the upper- and lower-side margins over alpha."""
    m_res = spec.sensitivity_to(spec.pv_nodes)[nodes]  # (K, R)
    m_rule = spec.sensitivity_to(spec.rule_nodes)[nodes]  # (K, A)
    lo_s, hi_s = (np.asarray(a, dtype=float) for a in support)
    n_k, h = nodes.size, lo_s.shape[0]
    up = np.zeros((h, n_k))
    dn = np.zeros((h, n_k))
    if m_res.shape[1] == 0 or n_k == 0:
        return up, dn
    ends = np.stack([m_rule.min(axis=1), m_rule.max(axis=1)], axis=1)  # (K, 2)
    c = (m_res[:, None, :] - ends[:, :, None]).reshape(2 * n_k, -1)  # (2K, R)
    cp, cn = np.maximum(c, 0.0), np.minimum(c, 0.0)
    # max over the box of c^T xi and of -c^T xi, per slot: (2K, H)
    rob_up = cp @ hi_s.T + cn @ lo_s.T
    rob_dn = -(cn @ hi_s.T + cp @ lo_s.T)
    up = rob_up.reshape(n_k, 2, h).max(axis=1).T
    dn = rob_dn.reshape(n_k, 2, h).max(axis=1).T
    if cap is MarginCap.ROBUST:
        return up, dn
    if samples is None:
        raise ValueError(f"cap = {cap} needs the samples")
    en = epsilon * np.abs(c).max(axis=1)
    for t in range(h):
        vals = c @ np.asarray(samples)[:, t, :].T  # (2K, N)
        lu = lipschitz_levels(vals, 1.0 - beta, en).reshape(n_k, 2).max(axis=1)
        ld = lipschitz_levels(-vals, 1.0 - beta, en).reshape(n_k, 2).max(axis=1)
        if cap is MarginCap.LIPSCHITZ:
            up[t], dn[t] = lu, ld
        else:  # exact: both bound the exact worst case
            up[t], dn[t] = np.minimum(up[t], lu), np.minimum(dn[t], ld)
    return up, dn


def _groups(spec: Stage2Spec, nodes: np.ndarray) -> np.ndarray:
    """Group label per node: equal labels for equal sensitivity rows (exact comparison)."""
    key = np.hstack([
        spec.sensitivity_to(spec.unit_nodes)[nodes],
        spec.sensitivity_to(spec.unit_nodes, reactive=True)[nodes],
        spec.sensitivity_to(spec.station_nodes)[nodes],
        spec.sensitivity_to(spec.pv_nodes)[nodes],
    ])
    if key.shape[1] == 0:
        return np.zeros(nodes.size, dtype=np.int64)
    _, label = np.unique(key, axis=0, return_inverse=True)
    return np.asarray(label, dtype=np.int64).reshape(-1)


def voltage_rows(
    spec: Stage2Spec,
    support: tuple[np.ndarray, np.ndarray] | None,
    *,
    samples: np.ndarray | None = None,
    beta: float = 0.95,
    epsilon: float = 0.0,
    cap: MarginCap = MarginCap.ROBUST,
    dominance: bool = True,
) -> ScreenedRows:
    """The voltage rows the stage-2 LP needs (module docstring), from the spec's bounds.

    ``support`` (each (H, R)) is the PV error box. ``cap`` (:class:`MarginCap`) bounds
    the margins: ``ROBUST`` the support's worst case, ``LIPSCHITZ`` the Lipschitz bound
    at level ``beta`` and radius ``epsilon`` of ``samples`` (N, H, R), ``EXACT`` the
    smaller of the two, ``NONE`` zero (no DR rows: the deterministic reference).

    ``dominance = False`` keeps every node that can bind. The optimum is the same either
    way; the soft fallback differs: its penalty sums the slack of the rows there are, so
    with dominance a group's violation counts once, at its worst node, and the violation
    report names that node (the pre-flight check keeps every node, to name them all).
    """
    if not isinstance(cap, MarginCap):
        choices = ", ".join(f"MarginCap.{m.name}" for m in MarginCap)
        raise ValueError(f"cap = {cap!r} must be one of {choices}")
    n = spec.n_nodes
    cand = np.arange(1, n)
    vc = constant_voltages(spec)
    v_lo, v_hi = decision_voltage_range(spec, vc)
    h = spec.n_slots
    if cap is not MarginCap.NONE and support is not None and spec.pv_nodes.size:
        cap_up, cap_dn = _margin_caps(spec, cand, support, samples, beta, epsilon, cap)
    else:
        cap_up = cap_dn = np.zeros((h, cand.size))
    hi_row = np.asarray(spec.bounds.v_hi_pu)
    lo_row = np.asarray(spec.bounds.v_lo_pu)
    can_up_t = v_hi[:, cand] + cap_up > hi_row - SCREEN_TOL_PU  # (H, L) per slot
    can_lo_t = v_lo[:, cand] - cap_dn < lo_row + SCREEN_TOL_PU
    can_up, can_lo = can_up_t.any(axis=0), can_lo_t.any(axis=0)
    label = _groups(spec, cand)
    keep = np.zeros(cand.size, dtype=bool)
    # dominance: per group and slot, the node nearest to each limit (its slack is smallest)
    slack_up = np.where(can_up[None, :], hi_row - vc[:, cand], np.inf)
    slack_lo = np.where(can_lo[None, :], vc[:, cand] - lo_row, np.inf)
    order = np.argsort(label, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(label[order]) != 0])
    bounds = np.r_[starts, order.size]
    if not dominance:
        keep = can_up | can_lo
        bounds = np.zeros(1, dtype=np.int64)  # no groups to walk
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        members = order[a:b]
        for slack, can in ((slack_up, can_up), (slack_lo, can_lo)):
            if not np.any(can[members]):
                continue
            keep[members[np.argmin(slack[:, members], axis=1)]] = True
    screened = ~(can_up | can_lo)
    return ScreenedRows(
        nodes=cand[keep], n_candidates=int(cand.size), n_groups=int(starts.size),
        n_screened=int(screened.sum()), n_dominated=int((~keep & ~screened).sum()),
        n_upper=int(can_up.sum()), n_lower=int(can_lo.sum()),
        sides=np.stack([can_up_t[:, keep], can_lo_t[:, keep]], axis=1),
    )


@dataclass(frozen=True)
class ReducedTree:
    """The tree spanned by a set of key nodes, with the chains between them contracted.

    ``nodes`` (E + 1,) network node indices, ``nodes[0] = 0`` (the root), parents before
    children; ``parent`` (E + 1,) position of each node's parent in ``nodes`` (-1 for the
    root); ``r``, ``x`` (E + 1,) resistance and reactance (p.u.) of the path from each
    node's parent to it (the sum of the contracted lines; 0 at the root).
    """

    nodes: np.ndarray
    parent: np.ndarray
    r: np.ndarray
    x: np.ndarray

    def position(self, nodes: np.ndarray) -> np.ndarray:
        """Positions in :attr:`nodes` of network nodes that are in the reduced tree."""
        order = np.argsort(self.nodes)
        pos = order[np.searchsorted(self.nodes[order], nodes)]
        if not np.array_equal(self.nodes[pos], nodes):
            raise ValueError("some nodes are not in the reduced tree")
        out: np.ndarray = pos
        return out


def reduced_tree(parent: np.ndarray, r: np.ndarray, x: np.ndarray, keys: np.ndarray
                 ) -> ReducedTree:
    """The root, the ``keys`` and every node where the paths to two keys part (so the tree
    is closed under lowest common ancestors); each kept node hangs from its nearest kept
    ancestor by the series impedance of the path between them.

    Decisions enter LinDistFlow only at the keys (the units), so the decision part of a
    line's flow is constant along a contracted chain and this tree's flow recursion is
    exactly the whole network's for the decision part of every kept node's voltage.
    """
    par = np.asarray(parent, dtype=np.int64)
    n = par.size
    key = np.zeros(n, dtype=bool)
    key[np.asarray(keys, dtype=np.int64)] = True
    key[0] = True
    order = breadth_first(par)[1]
    below = key.astype(np.int64)  # keys in each subtree
    branches = np.zeros(n, dtype=np.int64)  # children whose subtree holds a key
    for j in order[::-1][:-1]:
        p = par[j]
        if below[j] > 0:
            branches[p] += 1
        below[p] += below[j]
    kept = key | (branches >= 2)
    cum_r, cum_x = cumulative_impedance(par, r, x, order)
    anc = np.zeros(n, dtype=np.int64)  # nearest kept ancestor-or-self
    for j in order[1:]:
        anc[j] = j if kept[j] else anc[par[j]]
    nodes = order[kept[order]]
    pos = np.full(n, -1, dtype=np.int64)
    pos[nodes] = np.arange(nodes.size)
    up = np.r_[-1, anc[par[nodes[1:]]]]
    tpar = np.r_[-1, pos[up[1:]]]
    dr = np.r_[0.0, cum_r[nodes[1:]] - cum_r[up[1:]]]
    dx = np.r_[0.0, cum_x[nodes[1:]] - cum_x[up[1:]]]
    return ReducedTree(nodes=nodes, parent=tpar, r=dr, x=dx)

