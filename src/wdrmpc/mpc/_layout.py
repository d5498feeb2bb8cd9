"""The column and row layout of one stage-2 step block."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from wdrmpc.mpc._dr import DRTerms
    from wdrmpc.mpc._rows import ReducedTree
    from wdrmpc.mpc._spec import Stage2Spec

__all__ = ["StepLayout"]


class StepLayout:
    """Column and row offsets inside one step block of :class:`~wdrmpc.mpc.Stage2Model`.

    ``col[name]`` / ``row[name]`` are the slices of a variable group / row group within a
    block of ``n_col`` columns / ``n_row`` rows; :meth:`c` and :meth:`r` give the absolute
    indices of a group in block ``k``. The order of the groups is the module docstring's
    of :mod:`wdrmpc.mpc._model`.
    """

    def __init__(self, spec: Stage2Spec, dr: DRTerms, tree: ReducedTree) -> None:
        g, nm = spec.unit_nodes.size, spec.n_margin
        a, s = spec.rule_nodes.size, spec.station_nodes.size
        lines = spec.row_nodes.size
        n_v = tree.nodes.size - 1  # a voltage column per non-root LP node
        #: the DR unit's m_j come from the model's rows (:attr:`ProjectedDR.uses_m`)
        self.uses_m = bool(dr.uses_m)
        n_m = n_v if self.uses_m else 0
        # the flow recursion's columns and rows: a LinDistFlow tree's lines (a LinDist3Flow
        # grid writes its voltages as sensitivity rows and has none)
        edges = n_v if spec.grid.flows else 0
        m_edges = n_m if spec.grid.flows else 0
        col_sizes = [
            ("pg", g), ("qg", g), ("alpha", a), ("p0", 1), ("q0", 1),
            ("fp", edges), ("fq", edges), ("v", n_v), ("fa", m_edges), ("m", n_m),
            ("uV", lines), ("dV", lines), ("uG", nm), ("dG", nm),
            ("pb", s), ("pb_abs", s), ("soc", s), ("soc_prev", s),
            ("s_vu", lines), ("s_vl", lines), ("s_gu", nm), ("s_gl", nm), ("s_zl", s),
            ("s_zh", s),
            ("aux", dr.aux_per_step),
        ]
        row_sizes = [
            ("bal_p", 1), ("bal_q", 1), ("flow_p", edges), ("flow_q", edges), ("volt", n_v),
            ("flow_a", m_edges), ("m_rec", n_m),
            ("v_up", lines), ("v_lo", lines),
            ("g_up", nm), ("g_lo", nm), ("alpha_sum", 1), ("soc_dyn", s), ("soc_link", s),
            ("z_lo", s), ("z_hi", s),
            ("abs_pos", s), ("abs_neg", s), ("dr", dr.rows_per_step),
        ]
        self.col: dict[str, slice] = {}
        self.row: dict[str, slice] = {}
        off = 0
        for name, size in col_sizes:
            self.col[name] = slice(off, off + size)
            off += size
        self.n_col = off
        off = 0
        for name, size in row_sizes:
            self.row[name] = slice(off, off + size)
            off += size
        self.n_row = off
        self.slack_names = ("s_vu", "s_vl", "s_gu", "s_gl", "s_zl", "s_zh")

    def c(self, k: int, name: str) -> np.ndarray:
        sl = self.col[name]
        return np.arange(sl.start, sl.stop) + k * self.n_col

    def r(self, k: int, name: str) -> np.ndarray:
        sl = self.row[name]
        return np.arange(sl.start, sl.stop) + k * self.n_row
