"""The thermal limits of rated branches (MVA): ``P^2 + Q^2 <= S^2`` on the branch feeding
each rated node (FORMULATION section 11), on single-phase networks (LinDistFlow) and per
rated branch phase on three-phase feeders (LinDist3Flow, ``S = V_min kV_LN I_max``:
:func:`phase_rating_amps`; the grid's :class:`~wdrmpc.families.PhaseBranches` give the
flows as linear maps of the injections, the octagon is the same).

The plan keeps the inscribed regular octagon (``K = 8``): the rows
``P cos(2 pi k / K) + Q sin(2 pi k / K) <= S cos(pi / K)``, ``k = 0..K-1``, which lie
inside the circle and reach it at the octagon's vertices; the octagon's inner radius is
``cos(pi / 8) = 0.924`` of the rating, so in the worst direction the plan gives up 7.6 %
of it (docs/formulation.md). Rows ``k`` and ``k + 4`` are one direction's two sides, so a
branch declares four rows (:class:`~wdrmpc.families.Rows`, in MVA),

    x_k = cos(theta_k) P + sin(theta_k) Q  within  [-S cos(pi / 8), S cos(pi / 8)],

``P``, ``Q`` the branch's LinDistFlow flow, minus the sum of the injections below it
(lossless; on a phase grid LinDist3Flow's flow into the phase node), affine in the PV
errors under the decision rule (``Q`` fixed per slot), so each row takes its DR-CVaR
margin, screening and joint-target level as every limit row of the LP does. No margin:
the octagon is the plan's inner approximation. The realisations are judged on the circle
(:attr:`~wdrmpc.families.Family.judge`): the
violation is ``sqrt(P^2 + Q^2) - S`` in MVA, per branch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from wdrmpc.families._family import Family, PhaseBranches, Rows, RowSource, TreeView

if TYPE_CHECKING:
    from wdrmpc.config import GridConfig

__all__ = ["K_SIDES", "POLYGON_GAP", "THERMAL", "branch_ratings", "phase_rating_amps",
           "polygon_directions"]

#: Sides of the inscribed polygon.
K_SIDES = 8
#: The largest share of the rating the polygon gives up: ``1 - cos(pi / K)``.
POLYGON_GAP = 1.0 - float(np.cos(np.pi / K_SIDES))


def polygon_directions() -> tuple[np.ndarray, np.ndarray]:
    """``(cos, sin)`` of the four directions ``theta_k = 2 pi k / 8``, ``k = 0..3``, exact
    where they are 0 or 1 (row 0 reads ``P``, row 2 reads ``Q``)."""
    h = float(np.sqrt(0.5))
    return np.array([1.0, h, 0.0, -h]), np.array([0.0, h, 1.0, h])


def branch_ratings(network: TreeView, grid: GridConfig) -> np.ndarray:
    """``(n,)`` each node's branch rating (MVA) after ``grid.thermal_rating_scale`` and
    ``grid.thermal_default_mva``; NaN where unrated (and at the root)."""
    s = np.asarray(network.rating_mva if network.rating_mva is not None
                   else np.full(np.asarray(network.parent).size, np.nan), dtype=float)
    s = s * float(grid.thermal_rating_scale)
    if grid.thermal_default_mva is not None:
        s = np.where(np.isnan(s), float(grid.thermal_default_mva), s)
    s = s.copy()
    s[0] = np.nan
    return s


def _declare(source: RowSource, grid: GridConfig) -> Rows | None:
    """The rated branches' four rows each (module docstring): a tree's branches, or a
    phase grid's rated branch phases; none without a rated one."""
    if not grid.thermal:
        return None
    branches = source.branches()
    if branches is None:
        phases = source.phase_branches()
        return None if phases is None else _declare_phases(phases, grid, int(source.n_base))
    rating = branch_ratings(branches, grid)
    rated = np.flatnonzero(np.isfinite(rating))
    if rated.size == 0:
        return None
    below = -sp.csr_array(branches.below)[rated - 1]  # (M, n): P = -sum of injections below
    none = sp.csr_array(below.shape)
    return _octagon(below, none, none, below, rating[rated], rated.astype(np.int64),
                    int(source.n_base))


def phase_rating_amps(branches: PhaseBranches, grid: GridConfig) -> np.ndarray:
    """``(M,)`` each branch phase's current rating (A per conductor) after
    ``grid.thermal_rating_scale`` and ``grid.thermal_default_mva``: a line's ``normamps``,
    a transformer's kVA per phase over the node's line-to-neutral kV (its rated current
    at the bus's base voltage), and where neither is given the current of a balanced
    three-phase branch of ``thermal_default_mva`` at the base voltage (a third of it per
    phase over ``kV_LN``); NaN where unrated."""
    kv = np.asarray(branches.kv_ln, dtype=float)
    trafo = np.asarray(branches.trafo_kva, dtype=float)
    amps = np.where(np.isfinite(trafo), trafo / kv, np.asarray(branches.line_amps, float))
    amps = amps * float(grid.thermal_rating_scale)
    if grid.thermal_default_mva is not None:
        amps = np.where(np.isnan(amps), 1e3 * float(grid.thermal_default_mva) / 3.0 / kv, amps)
    out: np.ndarray = amps
    return out


def _declare_phases(branches: PhaseBranches, grid: GridConfig, n_base: int) -> Rows | None:
    """The rated branch phases' four rows each: ``|S_phi| <= V_min kV_LN I_max`` per phase
    (FORMULATION section 11: ``S = V_min I_max``, conservative while the voltage stays
    above ``v_min``), in MVA, on LinDist3Flow's flows."""
    amps = phase_rating_amps(branches, grid)
    rated = np.flatnonzero(np.isfinite(amps))
    if rated.size == 0:
        return None
    rating = float(grid.v_min_pu) * np.asarray(branches.kv_ln)[rated] * amps[rated] / 1e3
    pp, pq, qp, qq = branches.flows(rated)
    words = tuple(branches.words[int(k)] for k in rated)
    return _octagon(pp, pq, qp, qq, rating, np.asarray(branches.node)[rated].astype(np.int64),
                    n_base, words)


def _octagon(pp: sp.csr_array, pq: sp.csr_array, qp: sp.csr_array, qq: sp.csr_array,
             rating: np.ndarray, element_node: np.ndarray, n_base: int,
             words: tuple[str, ...] = ()) -> Rows:
    """Four rows per branch ``e`` (element-major: rows ``4e .. 4e + 3``),
    ``cos(theta_k) P + sin(theta_k) Q`` of the flows ``P = pp @ p + pq @ q``, ``Q = qp @ p +
    qq @ q`` ``(M, n)``, within ``+-S cos(pi / 8)``."""
    cos, sin = polygon_directions()
    m = rating.size
    at = np.repeat(np.arange(m), 4)
    c, s = sp.diags_array(np.tile(cos, m)), sp.diags_array(np.tile(sin, m))
    p_sens = sp.csr_array(c @ sp.csr_array(pp)[at] + s @ sp.csr_array(qp)[at])
    q_sens = sp.csr_array(c @ sp.csr_array(pq)[at] + s @ sp.csr_array(qq)[at])
    p_sens.eliminate_zeros()
    q_sens.eliminate_zeros()
    e = 4 * m
    side = np.repeat(rating * np.cos(np.pi / K_SIDES), 4)
    return Rows(family=_NAME, v_sens=sp.csr_array((e, n_base)), p_sens=p_sens, q_sens=q_sens,
                offset=np.zeros(e), lo=-side, hi=side, margin=np.zeros(e), element=at,
                element_node=element_node, limit=np.asarray(rating, dtype=float),
                words=tuple(w for w in words for _ in range(4)))


def _circle(rows: Rows, x: np.ndarray) -> np.ndarray:
    """``(M, c)`` each branch's ``sqrt(P^2 + Q^2) - S`` (MVA) from its rows' values
    ``(E, c)``: row 0 of a branch reads ``P``, row 2 reads ``Q``."""
    v = np.asarray(x, dtype=float)
    out: np.ndarray = np.hypot(v[0::4], v[2::4]) - rows.limit[:, None]
    return out


_NAME = "thermal"


THERMAL = Family(
    name=_NAME, label="branch thermal limits", unit="MVA", soft_name="thermal",
    reads_pv_days=True,
    row_labels=("branch rating, one side of the octagon (with DR-CVaR margin)",
                "branch rating, the opposite side of the octagon (with DR-CVaR margin)"),
    element="branch to bus",
    declare=_declare,
    judge=_circle,
)
