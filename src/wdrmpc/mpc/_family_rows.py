"""The rows network families declare, placed in the stage-2 problem on either grid model.

A family other than the voltages declares its rows (:class:`~wdrmpc.families.Rows`:
linear in the grid's readings and injections, in the family's unit, with the limits it
is judged by and the margin the plan keeps) from the grid's
:class:`~wdrmpc.families.RowSource`; :func:`place_rows` reads every declaring family of
the registry and places its rows as spec nodes after the grid's own (a
:class:`~wdrmpc.families.Readout` each). Both grid models then treat them alike: the
readings of a placed row are affine in the grid's readings and injections, so its
sensitivities (:func:`row_sensitivities`) are the grid's own composed with the row map,
and the LP writes it as a sensitivity row (no flows) whose limits, DR-CVaR margins
(every formulation), screening, joint-target levels and battery-feedback shift are the
LP's limit-row code, the voltages' too.

One scale for every limit row: a row's reading is ``mid + gain (x - centre)``, ``mid``
the centre of ``[v_min, v_max]``, ``centre`` that of the row's ``[lo, hi]``, and ``gain``
maps the row's plan interval ``[lo + margin, hi - margin]`` onto the plan's voltage band
``[v_min + m, v_max - m]`` (``m = grid.voltage_margin_pu``), so the screening's and the
projected cuts' absolute tolerances mean the same share of every limit, and the LP's
limit bounds are one band. CVaR is positively homogeneous and translation equivariant,
so every margin is exact under the map. A family judged row by row (no
:attr:`~wdrmpc.families.Family.judge`) is judged by the evaluation on its readings
against ``[v_min, v_max]`` over its scale: that is its ``[lo, hi]`` exactly when its
margin is the voltage margin in proportion (``margin = m (hi - lo) / (v_max - v_min)``),
which :func:`place_rows` checks; a family with a margin of its own declares a judge. Its
gain is therefore taken from its limits, ``gain = (v_max - v_min) / (hi - lo)``, which
maps them onto ``[v_min, v_max]`` and, by that margin, its plan interval onto the plan's
band: the same gain, free of the rounding of the narrowed interval (bit for bit the scale
the unbalance rows had when they were built as voltage nodes).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from wdrmpc.families import REGISTRY, Family, Readout, Rows, RowSource, by_name

if TYPE_CHECKING:
    from wdrmpc.config import GridConfig

__all__ = ["place_rows", "row_at", "row_names", "row_readings", "row_sensitivities"]


def place_rows(source: RowSource, grid: GridConfig, first: int) -> tuple[Readout, ...]:
    """Every declaring family's rows on a grid, in registry order, as spec nodes from
    ``first`` on (module docstring)."""
    mid = 0.5 * (grid.v_max_pu + grid.v_min_pu)
    full = 0.5 * (grid.v_max_pu - grid.v_min_pu)
    half = full - grid.voltage_margin_pu
    out: list[Readout] = []
    for fam in REGISTRY:
        if fam.declare is None:
            continue
        rows = fam.declare(source, grid)
        if rows is None or rows.size == 0:
            continue
        _check(fam, rows, int(source.n_base), grid)
        centre = 0.5 * (rows.lo + rows.hi)
        if fam.judge is None:  # its limits onto [v_min, v_max]: the same gain (docstring)
            gain = full / (0.5 * (rows.hi - rows.lo))
        else:
            gain = half / (0.5 * (rows.hi - rows.lo) - rows.margin)
        out.append(Readout(
            rows=rows, nodes=np.arange(first, first + rows.size, dtype=np.int64), mid=mid,
            centre=centre, gain=gain, v_sens=_scaled(rows.v_sens, gain),
            p_sens=_scaled(rows.p_sens, gain), q_sens=_scaled(rows.q_sens, gain),
            const=mid + gain * (rows.offset - centre)))
        first += rows.size
    return tuple(out)


def _scaled(m: sp.csr_array, gain: np.ndarray) -> sp.csr_array:
    """``diag(gain) @ m`` with ``m``'s entries in their order (a sparse product would
    reorder them, and with them the sums of the readings, by a rounding)."""
    out = sp.csr_array(m, copy=True)
    out.data = out.data * np.repeat(gain, np.diff(out.indptr))
    return out


def _check(fam: Family, rows: Rows, n_base: int, grid: GridConfig) -> None:
    """A family's declared rows fit the grid and leave the plan room."""
    e = rows.size
    for name in ("v_sens", "p_sens", "q_sens"):
        shape = getattr(rows, name).shape
        if shape != (e, n_base):
            raise ValueError(f"family {fam.name!r}: its rows' {name} is {shape}, not "
                             f"({e}, {n_base}) (its rows by the grid's nodes)")
    for name in ("lo", "hi", "margin", "element"):
        if np.shape(getattr(rows, name)) != (e,):
            raise ValueError(f"family {fam.name!r}: its rows' {name} needs one value per row")
    width = 0.5 * (rows.hi - rows.lo) - rows.margin
    if np.any(~(width > 0)):
        k = int(np.flatnonzero(~(width > 0))[0])
        raise ValueError(f"family {fam.name!r}: row {k} keeps no room between its limits "
                         f"[{rows.lo[k]:g}, {rows.hi[k]:g}] less its margin {rows.margin[k]:g}")
    if fam.judge is None:  # judged on its readings against [v_min, v_max] (docstring)
        span = grid.v_max_pu - grid.v_min_pu
        want = grid.voltage_margin_pu * (rows.hi - rows.lo) / span
        if not np.allclose(rows.margin, want, rtol=1e-12, atol=1e-15):
            raise ValueError(f"family {fam.name!r} is judged row by row, so its margin must "
                             "be the voltage margin in proportion to its limits; declare a "
                             "judge for a margin of its own")


def row_readings(readouts: tuple[Readout, ...], v: np.ndarray, p_inj: np.ndarray,
                 q_inj: np.ndarray) -> np.ndarray:
    """``(..., E)`` every placed row's reading from the grid's readings and injections
    ``(..., n_base)`` (no rows: an empty last axis)."""
    if not readouts:
        return np.zeros((*np.shape(v)[:-1], 0))
    return np.concatenate([r.readings(v, p_inj, q_inj) for r in readouts], axis=-1)


def row_sensitivities(readouts: tuple[Readout, ...], m_r: np.ndarray, m_x: np.ndarray,
                      cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(E, C)`` the placed rows' readings per MW and per MVAr injected at the grid's
    nodes ``cols``, from the grid's own sensitivities ``m_r``, ``m_x`` ``(n_base, C)``."""
    out_r, out_x = [], []
    for ro in readouts:
        r = ro.p_sens[:, cols].toarray()
        x = ro.q_sens[:, cols].toarray()
        if ro.v_sens.nnz:
            r = r + ro.v_sens @ m_r
            x = x + ro.v_sens @ m_x
        out_r.append(r)
        out_x.append(x)
    return np.vstack(out_r), np.vstack(out_x)


def row_at(readouts: tuple[Readout, ...], node: int) -> tuple[Readout, int] | None:
    """The placed rows holding spec node ``node`` and its position among them."""
    for r in readouts:
        if r.nodes.size and r.nodes[0] <= node <= r.nodes[-1]:
            return r, int(node - r.nodes[0])
    return None


def row_words(ro: Readout, i: int) -> str:
    """What row ``i`` of a placed family is, in words (``"branch to bus"``)."""
    words = ro.rows.words
    return words[i] if words else by_name(ro.family).element


def row_names(readouts: tuple[Readout, ...], base_names: np.ndarray) -> list[np.ndarray]:
    """Each placed row's name: its own, or its element's node's."""
    out = []
    for r in readouts:
        if r.rows.names:
            out.append(np.asarray(r.rows.names))
        else:
            out.append(np.asarray(base_names)[r.element_node[r.element]])
    return out
