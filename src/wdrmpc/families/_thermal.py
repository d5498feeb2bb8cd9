"""The thermal limits of rated branches (MVA): ``P^2 + Q^2 <= S^2`` on the branch feeding
each rated node (FORMULATION section 11), single-phase networks (LinDistFlow).

The plan keeps the inscribed regular octagon (``K = 8``): the rows
``P cos(2 pi k / K) + Q sin(2 pi k / K) <= S cos(pi / K)``, ``k = 0..K-1``, which lie
inside the circle and reach it at the octagon's vertices; the octagon's inner radius is
``cos(pi / 8) = 0.924`` of the rating, so in the worst direction the plan gives up 7.6 %
of it (docs/formulation.md). Rows ``k`` and ``k + 4`` are one direction's two sides, so a
branch declares four rows (:class:`~wdrmpc.families.Rows`, in MVA),

    x_k = cos(theta_k) P + sin(theta_k) Q  within  [-S cos(pi / 8), S cos(pi / 8)],

``P``, ``Q`` the branch's LinDistFlow flow, minus the sum of the injections below it
(lossless), affine in the PV errors under the decision rule (``Q`` fixed per slot), so
each row takes its DR-CVaR margin, screening and joint-target level as every limit row
of the LP does. No margin: the octagon is the plan's inner approximation. The
realisations are judged on the circle (:attr:`~wdrmpc.families.Family.judge`): the
violation is ``sqrt(P^2 + Q^2) - S`` in MVA, per branch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from wdrmpc.families._family import Family, Rows, RowSource, TreeView

if TYPE_CHECKING:
    from wdrmpc.config import GridConfig

__all__ = ["K_SIDES", "POLYGON_GAP", "THERMAL", "branch_ratings", "polygon_directions"]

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
    """The rated branches' four rows each (module docstring); none on a grid without
    single-phase branches or without a rated one."""
    branches = source.branches()
    if branches is None:
        return None
    rating = branch_ratings(branches, grid)
    rated = np.flatnonzero(np.isfinite(rating))
    if rated.size == 0:
        return None
    cos, sin = polygon_directions()
    below = sp.csr_array(branches.below)[rated - 1]  # (M, n): 1 below j
    # rows element-major: branch e's rows 4e .. 4e + 3; P = -sum of the injections below
    spread = below[np.repeat(np.arange(rated.size), 4)]  # (4M, n)
    p_sens = sp.csr_array(sp.diags_array(-np.tile(cos, rated.size)) @ spread)
    q_sens = sp.csr_array(sp.diags_array(-np.tile(sin, rated.size)) @ spread)
    p_sens.eliminate_zeros()
    q_sens.eliminate_zeros()
    e = 4 * rated.size
    side = np.repeat(rating[rated] * np.cos(np.pi / K_SIDES), 4)
    return Rows(family=_NAME, v_sens=sp.csr_array((e, source.n_base)), p_sens=p_sens,
                q_sens=q_sens, offset=np.zeros(e), lo=-side, hi=side, margin=np.zeros(e),
                element=np.repeat(np.arange(rated.size), 4),
                element_node=rated.astype(np.int64), limit=rating[rated])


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
