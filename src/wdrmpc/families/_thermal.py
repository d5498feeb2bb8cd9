"""The thermal limits of rated branches (MVA): ``P^2 + Q^2 <= S^2`` on the branch feeding
each rated node (FORMULATION section 11), single-phase networks (LinDistFlow).

The plan keeps the inscribed regular octagon (``K = 8``): the rows
``P cos(2 pi k / K) + Q sin(2 pi k / K) <= S cos(pi / K)``, ``k = 0..K-1``, which lie
inside the circle and reach it at the octagon's vertices; the octagon's inner radius is
``cos(pi / 8) = 0.924`` of the rating, so in the worst direction the plan gives up 7.6 %
of it (docs/formulation.md). Rows ``k`` and ``k + 4`` are one direction's two sides, so a
branch has four readout rows, each read as a voltage,

    r_k = mid + g (cos(theta_k) P + sin(theta_k) Q),   g = half / (S cos(pi / 8)),

``mid`` and ``half`` the centre and half width of the plan's voltage band
``[v_min + margin, v_max - margin]``: ``r_k`` is inside that band exactly when
``|cos(theta_k) P + sin(theta_k) Q| <= S cos(pi / 8)``. ``P``, ``Q`` is the branch's
LinDistFlow flow, the sum of the consumption below it (lossless), affine in the PV errors
under the decision rule (``Q`` fixed per slot), so each row takes its DR-CVaR margin,
screening and joint-target level through the voltage rows' code unchanged (the margin is
positively homogeneous: the gain is exact). The realisations are judged on the circle:
the violation is ``sqrt(P^2 + Q^2) - S`` in MVA, per branch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from wdrmpc.families._family import Family, GridView, Readout, TreeView, readouts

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


def _readout(network: TreeView, grid: GridConfig, first: int) -> Readout | None:
    """The rated branches' four rows each (module docstring), from spec node ``first``."""
    rating = branch_ratings(network, grid)
    rated = np.flatnonzero(np.isfinite(rating))
    if rated.size == 0:
        return None
    cos, sin = polygon_directions()
    half = 0.5 * (grid.v_max_pu - grid.v_min_pu) - grid.voltage_margin_pu
    mid = 0.5 * (grid.v_max_pu + grid.v_min_pu)
    below = sp.csr_array(network.path_matrix_sparse())[rated - 1]  # (M, n): 1 below j
    gain = half / (rating[rated] * np.cos(np.pi / K_SIDES))  # (M,)
    # rows element-major: branch e's rows 4e .. 4e + 3; P = -sum of the injections below
    scale_p = -np.tile(cos, rated.size) * np.repeat(gain, 4)
    scale_q = -np.tile(sin, rated.size) * np.repeat(gain, 4)
    spread = below[np.repeat(np.arange(rated.size), 4)]  # (4M, n)
    p_sens = sp.csr_array(sp.diags_array(scale_p) @ spread)
    q_sens = sp.csr_array(sp.diags_array(scale_q) @ spread)
    p_sens.eliminate_zeros()
    q_sens.eliminate_zeros()
    e = 4 * rated.size
    return Readout(family=_NAME, nodes=np.arange(first, first + e, dtype=np.int64),
                   p_sens=p_sens, q_sens=q_sens, offset=np.full(e, mid),
                   gain=np.repeat(gain, 4), element=np.repeat(np.arange(rated.size), 4),
                   element_node=rated.astype(np.int64), limit=rating[rated])


def _circle(ro: Readout, values: np.ndarray) -> np.ndarray:
    """``(M, c)`` each branch's ``sqrt(P^2 + Q^2) - S`` (MVA) from its rows' readings
    ``(E, c)``: row 0 of a branch reads ``P``, row 2 reads ``Q``."""
    v = np.asarray(values, dtype=float)
    p = (v[0::4] - ro.offset[0::4, None]) / ro.gain[0::4, None]
    q = (v[2::4] - ro.offset[2::4, None]) / ro.gain[2::4, None]
    out: np.ndarray = np.hypot(p, q) - ro.limit[:, None]
    return out


_NAME = "thermal"


def _on(grid: GridView) -> Readout | None:
    return next((r for r in readouts(grid) if r.family == _NAME), None)


def _nodes(grid: GridView) -> np.ndarray:
    ro = _on(grid)
    return np.zeros(0, dtype=np.int64) if ro is None else ro.nodes


THERMAL = Family(
    name=_NAME, label="branch thermal limits", unit="MVA", soft_name="thermal",
    reads_pv_days=True,
    row_labels=("branch rating, one side of the octagon (with DR-CVaR margin)",
                "branch rating, the opposite side of the octagon (with DR-CVaR margin)"),
    element="branch to bus",
    rows=_nodes,
    present=lambda grid: _on(grid) is not None,
    readout=_readout,
    measure=_circle,
)
