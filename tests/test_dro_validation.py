"""Bad inputs raise ValueError naming the argument; radius selection."""

from __future__ import annotations

import numpy as np
import pytest

from wdrmpc.dro import (
    RadiusRule,
    dr_cvar_block,
    empirical_cvar,
    select_radius,
    voltage_cuts,
    worst_case_cvar,
    worst_case_cvar_batch,
    worst_case_cvar_columns,
    worst_case_expectation,
)

X = np.random.default_rng(0).uniform(-1, 1, size=(10, 2))
BOX = (-np.ones(2), np.ones(2))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"beta": 0.0}, "beta"),
        ({"beta": 1.0}, "beta"),
        ({"beta": float("nan")}, "beta"),
        ({"epsilon": -0.1}, "epsilon"),
        ({"epsilon": float("inf")}, "epsilon"),
        ({"method": "wrong"}, "method"),
        ({"method": "exact"}, "method"),  # the choice travels as the enum, not its value
        ({"samples": np.full((3, 2), np.nan)}, "samples"),
        ({"samples": np.ones((3, 3))}, "c"),
        ({"support": (-np.ones(2), 0.5 * np.ones(2))}, "support"),
        ({"support": (np.ones(3), np.ones(3))}, "support"),
        ({"support": (np.ones(2), -np.ones(2))}, "support"),
    ],
)
def test_worst_case_cvar_bad_inputs(kwargs: dict, name: str) -> None:
    args = {"samples": X, "c": np.ones(2), "beta": 0.9, "epsilon": 0.1, "support": BOX}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        worst_case_cvar(**args)


def test_other_functions_bad_inputs() -> None:
    with pytest.raises(ValueError, match="values"):
        empirical_cvar([1.0, np.inf], 0.9)
    with pytest.raises(ValueError, match="C"):
        worst_case_cvar_batch(X, np.ones((4, 3)), 0.9, 0.1)
    with pytest.raises(ValueError, match="support"):
        worst_case_cvar_columns(X, 0.9, 0.1, support=(np.zeros(3), np.ones(3)))
    with pytest.raises(ValueError, match="b"):
        worst_case_expectation(np.ones((2, 2)), np.ones(3), X, 0.1)
    with pytest.raises(ValueError, match="h0"):
        dr_cvar_block(None, np.ones((2, 3)), X, 0.9, 0.1, n_y=2)
    with pytest.raises(ValueError, match="G"):
        dr_cvar_block(np.ones((3, 2)), np.ones((2, 2)), X, 0.9, 0.1)
    with pytest.raises(ValueError, match="n_y"):
        dr_cvar_block(None, np.ones((2, 2)), X, 0.9, 0.1)
    with pytest.raises(ValueError, match="m_lo"):
        voltage_cuts(np.ones((2, 2)), [1.0, 0.0], [0.0, 1.0], X, 0.9, 0.1)
    with pytest.raises(ValueError, match="tol"):
        voltage_cuts(np.ones((2, 2)), [0.0, 0.0], [1.0, 1.0], X, 0.9, 0.1, tol=0.0)


def test_support_tolerance_accepts_tiny_violation() -> None:
    x = X.copy()
    x[0, 0] = 1.0 + 1e-12
    v = worst_case_cvar(x, np.ones(2), 0.9, 0.1, support=BOX)
    assert np.isfinite(v)


def test_select_radius_cv_and_concentration() -> None:
    rng = np.random.default_rng(7)
    x = rng.normal(size=(60, 2))
    cand = [0.0, 0.05, 0.1, 0.2, 0.5, 1.0]
    sel = select_radius(x, np.ones(2), 0.9, cand, folds=5, reliability=0.8, rng=1)
    assert sel.epsilon in cand
    assert np.all(np.diff(sel.coverage) >= 0)  # certificates grow with eps
    assert np.all(np.diff(sel.mean_certificate) >= 0)
    i = cand.index(sel.epsilon)
    assert sel.coverage[i] >= 0.8
    assert i == 0 or sel.coverage[i - 1] < 0.8
    conc = select_radius(x, np.ones(2), 0.9, method=RadiusRule.CONCENTRATION, reliability=0.9)
    assert conc.epsilon > 0
    with pytest.raises(ValueError, match="folds"):
        select_radius(x, np.ones(2), 0.9, cand, folds=1)
    with pytest.raises(ValueError, match="method"):
        select_radius(x, np.ones(2), 0.9, cand, method="bogus")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="method"):  # the enum, not its value
        select_radius(x, np.ones(2), 0.9, method="concentration")  # type: ignore[arg-type]
