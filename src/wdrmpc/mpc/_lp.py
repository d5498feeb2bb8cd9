"""A fixed-structure sparse LP whose numbers change each period.

The stage-2 problem has the same variables, rows and sparsity pattern in every
period; only numbers move (loads, forecasts, prices, tube bounds and the
hour-dependent DR-CVaR coefficients). :class:`TemplateLP` assembles the pattern
once, precomputes the permutation from triplet order to HiGHS's column-wise
storage, and per period writes new values into preallocated arrays before handing
them to one persistent HiGHS instance, warm-started from a basis.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["INF", "Triplets", "TemplateLP"]

INF = float("inf")
#: HiGHS's defaults: a matrix entry at or above ``large_matrix_value`` is refused, a bound
#: or cost at or above ``infinite_bound`` / ``infinite_cost`` is read as infinite
_HIGHS_LARGE_MATRIX = 1e15
_HIGHS_INFINITE = 1e20


@dataclass
class Triplets:
    """Collects ``(row, col, value)`` entries; values may later be overwritten by slot."""

    rows: list[np.ndarray] = field(default_factory=list)
    cols: list[np.ndarray] = field(default_factory=list)
    vals: list[np.ndarray] = field(default_factory=list)
    _count: int = 0

    def add(self, rows: ArrayLike, cols: ArrayLike, vals: ArrayLike) -> slice:
        """Add entries and return the slice of their positions in the value vector."""
        r = np.asarray(rows, dtype=np.int64).ravel()
        c = np.asarray(cols, dtype=np.int64).ravel()
        v = np.broadcast_to(np.asarray(vals, dtype=float), r.shape).ravel().copy()
        if c.shape != r.shape:
            raise ValueError("rows and cols must have the same number of entries")
        self.rows.append(r)
        self.cols.append(c)
        self.vals.append(v)
        start = self._count
        self._count += r.size
        return slice(start, self._count)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Concatenated ``(rows, cols, values)``."""
        if not self.rows:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, np.zeros(0)
        return np.concatenate(self.rows), np.concatenate(self.cols), np.concatenate(self.vals)


class TemplateLP:
    """Sparse LP ``min c^T x  s.t.  rl <= A x <= ru,  cl <= x <= cu`` with a fixed pattern.

    Parameters
    ----------
    n_col, n_row : problem dimensions.
    triplets : the matrix entries; their order defines the value vector ``values``.
    """

    def __init__(self, n_col: int, n_row: int, triplets: Triplets, *,
                 name: str = "the stage-2 LP") -> None:
        rows, cols, vals = triplets.arrays()
        #: what the LP is, in the words of an error about its numbers
        self.name = name
        if rows.size and (rows.max() >= n_row or cols.max() >= n_col or rows.min() < 0):
            raise ValueError("matrix entry outside the declared dimensions")
        self.n_col = n_col
        self.n_row = n_row
        # one CSC pattern; perm maps triplet position -> CSC data position
        order = np.lexsort((rows, cols))
        keys = cols[order] * n_row + rows[order]
        if keys.size > 1 and np.any(keys[1:] == keys[:-1]):
            raise ValueError("duplicate matrix entry in the LP template")
        self._order = order
        self.entry_rows = rows
        self.entry_cols = cols
        self.indices = rows[order].astype(np.int32)
        self.start = np.zeros(n_col + 1, dtype=np.int32)
        np.cumsum(np.bincount(cols, minlength=n_col), out=self.start[1:])
        self.values = vals
        self.cost = np.zeros(n_col)
        self.col_lower = np.full(n_col, -INF)
        self.col_upper = np.full(n_col, INF)
        self.row_lower = np.full(n_row, -INF)
        self.row_upper = np.full(n_row, INF)
        self.offset = 0.0
        self._keys_sorted = keys
        self._continuous = np.zeros(n_col, dtype=np.int32)  # passModel's integrality

    def positions(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Positions in ``values`` of the pattern entries ``(rows, cols)``.

        Raises ``ValueError`` for an entry outside the pattern.
        """
        keys = np.asarray(cols, dtype=np.int64) * self.n_row + np.asarray(rows, dtype=np.int64)
        where = np.searchsorted(self._keys_sorted, keys)
        where = np.minimum(where, max(self._keys_sorted.size - 1, 0))
        if keys.size and (self._keys_sorted.size == 0 or np.any(self._keys_sorted[where] != keys)):
            raise ValueError("matrix entry outside the LP template's pattern")
        pos: np.ndarray = self._order[where]
        return pos

    @property
    def nnz(self) -> int:
        """Number of structural non-zeros (entries of the pattern)."""
        return int(self.indices.size)

    def csc_values(self) -> np.ndarray:
        """Current values in HiGHS's column-wise order."""
        out: np.ndarray = self.values[self._order]
        return out

    def pass_to(self, highs: Any) -> None:
        """Load the current numbers into ``highs`` (``Highs.passModel`` of the arrays).

        The array form of ``passModel`` reads the numpy buffers as they are; filling a
        ``highspy.HighsLp`` copies each array into its field element by element first, which
        on IEEE 9500's joint plan (1.8 M entries) took 0.34 s of a 1.3 s period against 0.1 s
        for this. The integrality array (every column continuous) is the overload's last,
        required argument; HiGHS still solves an LP.
        """
        import highspy

        self.check_numbers()
        status = highs.passModel(
            int(self.n_col), int(self.n_row), self.nnz,
            int(highspy.MatrixFormat.kColwise), int(highspy.ObjSense.kMinimize),
            float(self.offset), self.cost, self.col_lower, self.col_upper, self.row_lower,
            self.row_upper, self.start, self.indices, self.csc_values(), self._continuous)
        if status == highspy.HighsStatus.kError:
            raise RuntimeError(f"HiGHS refused {self.name} (passModel returned kError) "
                               "although every number is finite and in range")

    def problems(self) -> list[str]:
        """The numbers HiGHS cannot take, one line per kind: NaN or infinite matrix entries
        and costs, entries of ``1e15`` or more (HiGHS refuses them), NaN bounds, a lower
        bound of ``+inf`` (``>= 1e20``) or an upper one of ``-inf``; each with its count and
        the first entry (row and column, or the index). A NaN entry or cost HiGHS would
        even accept, and solve a different problem."""
        from wdrmpc.errors import shown

        out: list[str] = []

        def first(what: str, bad: np.ndarray, values: np.ndarray, where: Any) -> None:
            idx = np.flatnonzero(bad)
            if idx.size:
                k = int(idx[0])
                out.append(f"{idx.size} {what}, the first {where(k)} = {shown(values[k])}")

        vals = self.values
        entry = lambda k: (f"at row {int(self.entry_rows[k])}, column "  # noqa: E731
                           f"{int(self.entry_cols[k])}")
        first("matrix entries not finite (NaN or inf)", ~np.isfinite(vals), vals, entry)
        first(f"matrix entries of magnitude >= {_HIGHS_LARGE_MATRIX:g} (HiGHS refuses them)",
              np.isfinite(vals) & (np.abs(vals) >= _HIGHS_LARGE_MATRIX), vals, entry)
        first("costs not finite (NaN or inf)", ~np.isfinite(self.cost), self.cost,
              lambda k: f"of column {k}")
        for kind, lo, hi in (("column", self.col_lower, self.col_upper),
                             ("row", self.row_lower, self.row_upper)):
            at = functools.partial("of {} {}".format, kind)
            first(f"{kind} lower bounds NaN", np.isnan(lo), lo, at)
            first(f"{kind} upper bounds NaN", np.isnan(hi), hi, at)
            first(f"{kind} lower bounds at +inf (>= {_HIGHS_INFINITE:g})",
                  lo >= _HIGHS_INFINITE, lo, at)
            first(f"{kind} upper bounds at -inf (<= -{_HIGHS_INFINITE:g})",
                  hi <= -_HIGHS_INFINITE, hi, at)
        if not np.isfinite(self.offset):
            out.append(f"the objective offset is {self.offset!r}")
        return out

    def check_numbers(self) -> None:
        """Raise :class:`~wdrmpc.errors.SolverInputError` naming the LP and every kind of
        number HiGHS cannot take (:meth:`problems`) before they reach it."""
        bad = self.problems()
        if bad:
            from wdrmpc.errors import SolverInputError

            raise SolverInputError(
                f"{self.name} cannot be handed to HiGHS: " + "; ".join(bad) + ". The numbers "
                "of the model it was built from are broken: on a three-phase feeder a "
                "grid.load_scale beyond the linear model's operating point does this "
                "(`wdrmpc check` names it); if no setting explains it, this is a bug in "
                "wdrmpc: please report it with the command")
