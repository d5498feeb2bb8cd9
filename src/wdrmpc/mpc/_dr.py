"""The three ways DR-CVaR constraints enter the stage-2 LP, behind one interface.

Per slot ``t`` the uncertain constraints certified are, in this order,

* voltage upper side of every non-root node ``j``: ``sup CVaR(c_j(alpha)^T xi) <= uV_j``,
* voltage lower side: ``sup CVaR(-c_j(alpha)^T xi) <= dV_j``,
* generator upper side of every DG ``g``: ``sup CVaR(-alpha_g 1^T xi) <= uG_g``,
* generator lower side: ``sup CVaR(alpha_g 1^T xi) <= dG_g``,

with ``c_j(alpha) = M[j, res] - (sum_a M[j, a] alpha_a) 1`` (FORMULATION sections 2-4).
Each unit supplies, for one horizon step at absolute slot ``t``, matrix entries and
row bounds inside a fixed pattern, so the LP is assembled once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import scipy.sparse as sp

from wdrmpc.config import Formulation, Reformulation
from wdrmpc.mpc._lp import INF

if TYPE_CHECKING:
    from wdrmpc.dro import DRBlock

__all__ = [
    "DRTerms", "NoDR", "PerSampleDR", "ProjectedDR", "StepCols", "StepEntries",
    "build_projected_dr", "per_sample_reformulation",
]


@dataclass(frozen=True)
class StepCols:
    """Column indices of one horizon step that the DR rows touch."""

    alpha: np.ndarray
    u_v: np.ndarray
    d_v: np.ndarray
    u_g: np.ndarray
    d_g: np.ndarray
    #: the model's ``m_j = sum_a M[j, a] alpha_a`` of each row node (units with ``uses_m``)
    m: np.ndarray | None = None


@dataclass(frozen=True)
class StepEntries:
    """Matrix entries (absolute row/col), row bounds and aux column bounds of one step."""

    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    row_lower: np.ndarray
    row_upper: np.ndarray
    aux_lower: np.ndarray
    aux_upper: np.ndarray


class DRTerms(Protocol):
    """Contract of a DR reformulation unit (exact, Lipschitz or projected).

    Every hook :class:`~wdrmpc.mpc.Stage2Model` reads is declared here, and every unit
    gives each one a value (no probing for optional ones).
    """

    name: str

    @property
    def rows_per_step(self) -> int:
        """LP rows the unit adds per horizon step."""
        ...

    @property
    def aux_per_step(self) -> int:
        """Auxiliary LP columns the unit adds per horizon step."""
        ...

    @property
    def fixed_pattern(self) -> bool:
        """Whether the entries' positions are the same in every slot (then a period
        changes values in place, and a unit of the same pattern can replace it through
        :meth:`~wdrmpc.mpc.Stage2Model.reconfigure`)."""
        ...

    @property
    def uses_m(self) -> bool:
        """Whether the rows read the model's ``m_j`` columns (:attr:`StepCols.m`)."""
        ...

    @property
    def keep(self) -> np.ndarray | None:
        """(2, L, J) which (side, node, cut) rows the LP keeps; a node without any on a
        side gets no margin there. None: the unit has no cut rows."""
        ...

    def m_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounds of the model's ``m_j`` columns the unit states (None: none)."""
        ...

    def entries(self, t: int, cols: StepCols, row0: int, aux0: int) -> StepEntries:
        """Slot ``t``'s matrix entries, row bounds and auxiliary bounds of one step."""
        ...

    def pattern(self, cols: StepCols, row0: int, aux0: int) -> StepEntries:
        """The entry pattern of one step, covering every slot's entries."""
        ...


#: The DR-CVaR reformulation of each per-sample formulation (:class:`PerSampleDR`).
_PER_SAMPLE = {Formulation.EXACT: Reformulation.EXACT,
               Formulation.LIPSCHITZ: Reformulation.LIPSCHITZ}


def per_sample_reformulation(form: Formulation) -> Reformulation:
    """The reformulation of a per-sample formulation's rows (``EXACT`` or ``LIPSCHITZ``;
    the projected form has none: it is :class:`ProjectedDR`)."""
    if not isinstance(form, Formulation) or form not in _PER_SAMPLE:
        raise ValueError(f"formulation {form!r} has no per-sample rows; one of "
                         f"{', '.join(f'Formulation.{f.name}' for f in _PER_SAMPLE)}")
    return _PER_SAMPLE[form]


class ProjectedDR:
    """Projected form (FORMULATION section 4): no per-sample rows.

    Parameters
    ----------
    m_rule : (L, A) sensitivities ``M[j, a]`` of non-root nodes to the rule participants.
    kappa_plus, kappa_minus : (H,) ``sup CVaR(s_t)`` and ``sup CVaR(-s_t)`` per slot, or
        (H, G) with a constant per DG (rows at levels of their own, risk allocation).
    up_slope, up_intercept, lo_slope, lo_intercept : (H, L, J) cuts of the voltage
        functions ``phi_j^+(m)``, ``phi_j^-(m)`` per slot (padded to a common ``J``).
    gap : (H, L) the interpolation gap the grid refinement reached (conservatism).
    n_gen : number of DGs (the first ``n_gen`` rule participants).
    """

    name = "projected"
    fixed_pattern = True  # the entries' positions do not depend on the slot
    #: the cut rows read the model's ``m_j`` columns (:attr:`StepCols.m`): the model
    #: defines them by a recursion on the tree, ``O(nodes)`` entries instead of ``L x A``
    uses_m = True

    def __init__(
        self,
        *,
        m_rule: np.ndarray,
        kappa_plus: np.ndarray,
        kappa_minus: np.ndarray,
        up_slope: np.ndarray,
        up_intercept: np.ndarray,
        lo_slope: np.ndarray,
        lo_intercept: np.ndarray,
        gap: np.ndarray,
        n_gen: int,
        active: np.ndarray | None = None,
    ) -> None:
        self.m_rule = np.asarray(m_rule, dtype=float)
        self.kappa_plus = np.asarray(kappa_plus, dtype=float)
        self.kappa_minus = np.asarray(kappa_minus, dtype=float)
        self.up_slope = np.asarray(up_slope, dtype=float)
        self.up_intercept = np.asarray(up_intercept, dtype=float)
        self.lo_slope = np.asarray(lo_slope, dtype=float)
        self.lo_intercept = np.asarray(lo_intercept, dtype=float)
        self.gap = np.asarray(gap, dtype=float)
        self.n_gen = n_gen
        self.n_rows, self.n_rule = self.m_rule.shape
        self.n_cuts = self.up_slope.shape[2]
        # (H, 2, L, J) mask of distinct cuts; padded duplicates become free rows
        self.active = (np.ones((self.up_slope.shape[0], 2, self.n_rows, self.n_cuts), bool)
                       if active is None else np.asarray(active, dtype=bool))
        # rows kept in the LP: a (side, node, cut) that is a distinct cut in some slot.
        # Padding that no slot uses is dropped, so a node whose interval is a point (one
        # cut in every slot) costs one row, not J.
        self.keep: np.ndarray = np.asarray(self.active.any(axis=0))  # (2, L, J)
        self.n_cut_rows = int(self.keep.sum())

    @property
    def rows_per_step(self) -> int:
        return self.n_cut_rows + 2 * self.n_gen

    @property
    def aux_per_step(self) -> int:
        return 0  # m_j is the model's column (StepCols.m)

    def m_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``m_j`` lies in ``[min_a M[j, a], max_a M[j, a]]`` for alpha on the simplex,
        where the cuts are valid (bounds the model may state; they never bind)."""
        return self.m_rule.min(axis=1), self.m_rule.max(axis=1)

    def _structure(self, cols: StepCols, row0: int) -> tuple[np.ndarray, ...]:
        """Rows: the kept voltage cuts, then the kappa rows.

        A cut row ``margin - p m_j >= q`` has one coefficient that changes with the slot,
        so a period changes one matrix entry per cut instead of one per participant.
        """
        if cols.m is None:
            raise ValueError("the projected DR unit needs the model's m columns (StepCols.m)")
        n_l, n_j, n_g = self.n_rows, self.n_cuts, self.n_gen
        n_k = self.n_cut_rows
        m_cols = np.asarray(cols.m)
        cut_rows = row0 + np.arange(n_k)
        margin_cols = np.stack([cols.u_v, cols.d_v])[:, :, None].repeat(n_j, axis=2)
        node_of = np.broadcast_to(np.arange(n_l)[None, :, None], self.keep.shape)[self.keep]
        r_cut = np.concatenate([cut_rows, cut_rows])
        c_cut = np.concatenate([margin_cols[self.keep], m_cols[node_of]])
        g0 = row0 + n_k
        g_rows = g0 + np.arange(2 * n_g)
        r_g = np.concatenate([g_rows, g_rows])
        c_g = np.concatenate([cols.u_g, cols.d_g, cols.alpha[:n_g], cols.alpha[:n_g]])
        return r_cut, c_cut, r_g, c_g

    def entries(self, t: int, cols: StepCols, row0: int, aux0: int) -> StepEntries:
        r_c, c_c, r_g, c_g = self._structure(cols, row0)
        # an inactive cut (padding, or a side that cannot bind in this slot) is a free row
        # with slope 0, so it changes no matrix entry between such slots
        slopes = np.where(self.active[t], np.stack([self.up_slope[t], self.lo_slope[t]]),
                          0.0)[self.keep]  # (K,)
        intercepts = np.stack([self.up_intercept[t], self.lo_intercept[t]])
        v_cut = np.concatenate([np.ones(slopes.size), -slopes])
        v_g = np.concatenate(
            [np.ones(2 * self.n_gen),
             -np.broadcast_to(self.kappa_minus[t], (self.n_gen,)),
             -np.broadcast_to(self.kappa_plus[t], (self.n_gen,))]
        )
        rows = np.concatenate([r_c, r_g])
        cols_all = np.concatenate([c_c, c_g])
        vals = np.concatenate([v_cut, v_g])
        cut_lower = np.where(self.active[t], intercepts, -INF)[self.keep]
        lower = np.concatenate([cut_lower, np.zeros(2 * self.n_gen)])
        upper = np.full(cut_lower.size + 2 * self.n_gen, INF)
        return StepEntries(rows, cols_all, vals, lower, upper, np.zeros(0), np.zeros(0))

    def pattern(self, cols: StepCols, row0: int, aux0: int) -> StepEntries:
        return self.entries(0, cols, row0, aux0)


class PerSampleDR:
    """Per-sample forms: exact (Mohajerin Esfahani & Kuhn) or Lipschitz (the paper's Prop. 2).

    Rows and auxiliary variables come from :func:`wdrmpc.dro.dr_cvar_block`; their
    number grows with the sample count ``N`` (the paper's formulation).

    Parameters
    ----------
    m_rule : (L, A) sensitivities of non-root nodes to the rule participants.
    m_res : (L, R) sensitivities of non-root nodes to the PV units.
    samples : (N, H, R) PV forecast-error samples.
    support : ``(lo, hi)`` each (H, R), or None.
    beta, epsilon : CVaR level and Wasserstein radius.
    method : the reformulation, ``Reformulation.EXACT`` or ``Reformulation.LIPSCHITZ``
        (:func:`per_sample_reformulation` of the configured formulation).
    n_gen : number of DGs (first ``n_gen`` rule participants).
    """

    #: a slot's blocks differ in their pattern (the sample rows of each slot)
    fixed_pattern = False
    uses_m = False
    keep: np.ndarray | None = None  # no cut rows

    def __init__(
        self,
        *,
        m_rule: np.ndarray,
        m_res: np.ndarray,
        samples: np.ndarray,
        support: tuple[np.ndarray, np.ndarray] | None,
        beta: float,
        epsilon: float,
        method: Reformulation,
        n_gen: int,
    ) -> None:
        if not isinstance(method, Reformulation):
            raise ValueError(f"method must be a Reformulation member, got {method!r}")
        self.name = method.value
        self.m_rule = np.asarray(m_rule, dtype=float)
        self.m_res = np.asarray(m_res, dtype=float)
        self.samples = np.asarray(samples, dtype=float)
        self.support = support
        self.beta = beta
        self.epsilon = epsilon
        self.method = method
        self.n_gen = n_gen
        self.n_rows, self.n_rule = self.m_rule.shape
        self.d = self.m_res.shape[1]
        self._g, self._h0 = self._affine_maps()
        self._cache: dict[int, DRBlock] = {}
        probe = self._block(0)
        self._rows = int(probe.A_y.shape[0]) + self.n_con
        self._aux = int(probe.n_aux)
        self._local_union: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def n_con(self) -> int:
        return 2 * self.n_rows + 2 * self.n_gen

    def _affine_maps(self) -> tuple[sp.csr_array, np.ndarray]:
        n_a, n_g, d = self.n_rule, self.n_gen, self.d
        # G: (n_con*d, A); h0: (n_con, d)
        blocks = [
            np.repeat(-self.m_rule[:, None, :], d, axis=1),  # voltage upper (L, d, A)
            np.repeat(self.m_rule[:, None, :], d, axis=1),  # voltage lower
        ]
        eye = np.eye(n_a)[:n_g]  # (G, A)
        blocks.append(np.repeat(-eye[:, None, :], d, axis=1))
        blocks.append(np.repeat(eye[:, None, :], d, axis=1))
        g = np.concatenate(blocks, axis=0).reshape(-1, n_a)
        h0 = np.concatenate([self.m_res, -self.m_res, np.zeros((2 * n_g, d))], axis=0)
        return sp.csr_array(g), h0

    def _block(self, t: int) -> DRBlock:
        block = self._cache.get(t)
        if block is None:
            from wdrmpc.dro import dr_cvar_block

            support = None
            if self.support is not None:
                support = (self.support[0][t], self.support[1][t])
            block = dr_cvar_block(
                self._g, self._h0, self.samples[:, t, :], self.beta, self.epsilon,
                support=support, method=self.method, n_y=self.n_rule,
            )
            if len(self._cache) >= max(64, self.samples.shape[1]):  # keep every slot
                self._cache.clear()
            self._cache[t] = block
        return block

    @property
    def rows_per_step(self) -> int:
        return self._rows

    @property
    def aux_per_step(self) -> int:
        return self._aux

    def m_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        return None  # the rows do not read the model's m_j

    def _local(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slot ``t``'s entries in step-local terms: the row within the step's block, a
        column code (``a`` for share ``a``, ``A + z`` for auxiliary ``z``, ``A + n_aux + i``
        for margin ``i``; decoded by :meth:`_column_lut`) and the value."""
        blk = self._block(t)
        n_a, n_aux = self.n_rule, self._aux
        a_y, a_z = sp.coo_array(blk.A_y), sp.coo_array(blk.A_z)
        v_y, v_z = sp.coo_array(blk.value_y), sp.coo_array(blk.value_z)
        n_blk = int(a_y.shape[0])
        rows = np.concatenate([a_y.row, a_z.row, n_blk + v_y.row, n_blk + v_z.row,
                               n_blk + np.arange(self.n_con)]).astype(np.int64)
        codes = np.concatenate([a_y.col, n_a + a_z.col, v_y.col, n_a + v_z.col,
                                n_a + n_aux + np.arange(self.n_con)]).astype(np.int64)
        vals = np.concatenate([a_y.data, a_z.data, v_y.data, v_z.data, -np.ones(self.n_con)])
        return rows, codes, vals

    def _column_lut(self, cols: StepCols, aux0: int) -> np.ndarray:
        """The model column of each step-local column code of :meth:`_local`."""
        return np.concatenate([np.asarray(cols.alpha), aux0 + np.arange(self._aux),
                               cols.u_v, cols.d_v, cols.u_g, cols.d_g]).astype(np.int64)

    def entries(self, t: int, cols: StepCols, row0: int, aux0: int) -> StepEntries:
        blk = self._block(t)
        rows, codes, vals = self._local(t)
        upper = np.concatenate([blk.b, -np.asarray(blk.value_const)])
        return StepEntries(
            row0 + rows, self._column_lut(cols, aux0)[codes], vals,
            np.full(upper.size, -INF), upper,
            np.asarray(blk.aux_lb, dtype=float),
            np.asarray(blk.aux_ub, dtype=float),
        )

    def _local_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Union over all slots of :meth:`_local`'s (row, column code) pairs, computed once."""
        if self._local_union is None:
            width = self.n_rule + self._aux + self.n_con
            keys = np.unique(np.concatenate(
                [r * width + c for r, c, _ in map(self._local, range(self.samples.shape[1]))]))
            self._local_union = (keys // width, keys % width)
        return self._local_union

    def pattern(self, cols: StepCols, row0: int, aux0: int) -> StepEntries:
        """Union of the entry patterns over all slots (blocks are computed once and cached),
        sorted by row, then column: the step-local union (:meth:`_local_pattern`) placed at
        this step's rows and columns."""
        first = self.entries(0, cols, row0, aux0)
        rows_l, codes = self._local_pattern()
        rows, cs = row0 + rows_l, self._column_lut(cols, aux0)[codes]
        order = np.lexsort((cs, rows))
        return StepEntries(rows[order], cs[order], np.zeros(rows.size), first.row_lower,
                           first.row_upper, first.aux_lower, first.aux_upper)


def build_projected_dr(
    *,
    m_rule: np.ndarray,
    m_res: np.ndarray,
    samples: np.ndarray,
    support: tuple[np.ndarray, np.ndarray] | None,
    beta: float,
    epsilon: float,
    method: Reformulation,
    n_gen: int,
    tol: float = 1e-4,
    max_points: int = 65,
    sides: np.ndarray | None = None,
) -> ProjectedDR:
    """Precompute the projected form for every slot: ``kappa`` and the voltage cuts.

    ``samples`` has shape (N, H, R). ``method`` (a :class:`~wdrmpc.config.Reformulation`)
    is the reformulation used to evaluate ``kappa_t`` and ``phi_k`` at the grid points.
    ``sides`` (H, 2, L): whether each node's upper / lower limit can bind in each slot
    (:class:`~wdrmpc.mpc.ScreenedRows`); a side that cannot gets free cut rows there, and
    none where it cannot in any slot.
    """
    from wdrmpc.dro import kappa, voltage_cuts

    n_slots = samples.shape[1]
    m_lo = m_rule.min(axis=1)
    m_hi = m_rule.max(axis=1)
    kp = np.zeros(n_slots)
    km = np.zeros(n_slots)
    cuts = []
    for t in range(n_slots):
        sup = None if support is None else (support[0][t], support[1][t])
        kp[t], km[t] = kappa(samples[:, t, :], beta, epsilon, support=sup, method=method)
        if m_rule.shape[0] == 0:  # no voltage row can bind: generator rows only
            continue
        cuts.append(voltage_cuts(m_res, m_lo, m_hi, samples[:, t, :], beta, epsilon,
                                 support=sup, method=method, tol=tol, max_points=max_points))
    if not cuts:
        none = np.zeros((n_slots, 0, 1))
        return ProjectedDR(m_rule=m_rule, kappa_plus=kp, kappa_minus=km, up_slope=none,
                           up_intercept=none, lo_slope=none, lo_intercept=none,
                           gap=np.zeros((n_slots, 0)), n_gen=n_gen)
    n_j = max(max(c.p_upper.shape[1], c.p_lower.shape[1]) for c in cuts)
    j_index = np.arange(n_j)
    active = np.stack([
        np.stack([j_index[None, :] < c.n_cuts_upper[:, None],
                  j_index[None, :] < c.n_cuts_lower[:, None]])
        for c in cuts
    ])

    if sides is not None:
        active &= np.asarray(sides, dtype=bool)[:, :, :, None]

    def pad(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[:, -1:], n_j - a.shape[1], axis=1)], axis=1)

    return ProjectedDR(
        m_rule=m_rule,
        kappa_plus=kp,
        kappa_minus=km,
        up_slope=np.stack([pad(c.p_upper) for c in cuts]),
        up_intercept=np.stack([pad(c.q_upper) for c in cuts]),
        lo_slope=np.stack([pad(c.p_lower) for c in cuts]),
        lo_intercept=np.stack([pad(c.q_lower) for c in cuts]),
        gap=np.stack([np.maximum(c.gap_upper, c.gap_lower) for c in cuts]),
        n_gen=n_gen,
        active=active,
    )


class NoDR:
    """No DR rows (deterministic reference): margins are fixed to zero."""

    name = "none"
    rows_per_step = 0
    aux_per_step = 0
    fixed_pattern = False
    uses_m = False
    keep: np.ndarray | None = None

    def m_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        return None

    def entries(self, t: int, cols: StepCols, row0: int, aux0: int) -> StepEntries:
        raise NotImplementedError

    def pattern(self, cols: StepCols, row0: int, aux0: int) -> StepEntries:
        empty = np.zeros(0, dtype=np.int64)
        return StepEntries(empty, empty, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0),
                           np.zeros(0))
