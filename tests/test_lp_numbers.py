"""Numbers HiGHS cannot take never reach it: a named error says which LP, which array and
which entry (issue #35, item 6: ``HiGHS refused the stage-2 LP`` was an internal error)."""

from __future__ import annotations

import highspy
import numpy as np
import pytest

from wdrmpc.errors import SolverInputError
from wdrmpc.mpc._lp import TemplateLP, Triplets


def _lp() -> TemplateLP:
    """min x0 + x1 s.t. 1 <= x0 + 2 x1 <= 5, 1 <= 3 x1 <= 5, 0 <= x <= 10."""
    t = Triplets()
    t.add([0, 0, 1], [0, 1, 1], [1.0, 2.0, 3.0])
    lp = TemplateLP(2, 2, t, name="the test LP")
    lp.cost[:] = 1.0
    lp.col_lower[:], lp.col_upper[:] = 0.0, 10.0
    lp.row_lower[:], lp.row_upper[:] = 1.0, 5.0
    return lp


def _highs() -> highspy.Highs:
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    return h


def test_a_sound_lp_passes_and_solves() -> None:
    lp = _lp()
    assert lp.problems() == []
    h = _highs()
    lp.pass_to(h)
    h.run()
    assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal


# each broken number, the words naming it (array, first entry) and whether HiGHS itself
# refuses it (kError) or would take it silently and solve another problem
BROKEN = [
    ("values", 2, np.inf, r"1 matrix entries not finite .* at row 1, column 1 = inf", True),
    ("values", 0, np.nan, r"1 matrix entries not finite .* at row 0, column 0 = nan", False),
    ("values", 1, 1e16, r"1 matrix entries of magnitude >= 1e\+15 .* at row 0, column 1", True),
    ("cost", 1, np.nan, r"1 costs not finite .* of column 1 = nan", False),
    ("col_lower", 0, np.nan, r"1 column lower bounds NaN, the first of column 0", True),
    ("col_lower", 1, np.inf, r"column lower bounds at \+inf .* of column 1 = inf", True),
    ("col_upper", 0, -np.inf, r"column upper bounds at -inf .* of column 0", True),
    ("row_lower", 1, 1e25, r"row lower bounds at \+inf .* of row 1 = 1e\+25", True),
    ("row_upper", 0, np.nan, r"row upper bounds NaN, the first of row 0", True),
]


@pytest.mark.parametrize(("array", "k", "value", "words", "refused"), BROKEN)
def test_a_broken_number_is_a_named_error_before_highs(array, k, value, words, refused) -> None:
    lp = _lp()
    getattr(lp, array)[k] = value
    with pytest.raises(SolverInputError, match=words) as err:
        lp.pass_to(_highs())
    assert str(err.value).startswith("the test LP cannot be handed to HiGHS")
    # the scan is not a stricter rule than the solver's: HiGHS refuses these itself, or
    # (NaN entries, NaN costs) accepts them and solves a different problem
    h = _highs()
    status = h.passModel(int(lp.n_col), int(lp.n_row), lp.nnz,
                         int(highspy.MatrixFormat.kColwise), int(highspy.ObjSense.kMinimize),
                         0.0, lp.cost, lp.col_lower, lp.col_upper, lp.row_lower,
                         lp.row_upper, lp.start, lp.indices, lp.csc_values(),
                         np.zeros(lp.n_col, dtype=np.int32))
    assert (status == highspy.HighsStatus.kError) is refused


def test_every_kind_of_fault_is_listed_with_its_count() -> None:
    lp = _lp()
    lp.values[:] = np.inf
    lp.row_upper[:] = np.nan
    text = "; ".join(lp.problems())
    assert "3 matrix entries not finite" in text
    assert "2 row upper bounds NaN" in text
