"""Exact 1-D worst-case CVaR columns against the primal transport LP."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from test_dro_reference import candidates_1d, primal_cvar_lp
from wdrmpc.config import Reformulation
from wdrmpc.dro import empirical_cvar, worst_case_cvar_columns


@pytest.mark.parametrize("seed", range(6))
def test_columns_exact_matches_primal_lp(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(3, 25)), 3
    x = rng.uniform(-1.0, 1.0, size=(n, m))
    lo, hi = np.full(m, -1.5), rng.uniform(1.0, 3.0, size=m)
    beta = float(rng.uniform(0.5, 0.97))
    eps = float(rng.uniform(0.0, 0.8))
    got = worst_case_cvar_columns(x, beta, eps, support=(lo, hi))
    for j in range(m):
        ref = primal_cvar_lp(x[:, [j]], np.ones(1), beta, eps, candidates_1d(x[:, j], lo[j], hi[j]))
        np.testing.assert_allclose(got[j], ref, rtol=1e-7, atol=1e-7)


def test_columns_limits() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(40, 4))
    hi = x.max(axis=0) + 1.0
    lo = x.min(axis=0) - 1.0
    emp = np.array([empirical_cvar(x[:, j], 0.9) for j in range(4)])
    np.testing.assert_allclose(worst_case_cvar_columns(x, 0.9, 0.0, support=(lo, hi)), emp)
    ex = worst_case_cvar_columns(x, 0.9, 0.3, support=(lo, hi))
    lip = worst_case_cvar_columns(x, 0.9, 0.3, support=(lo, hi), method=Reformulation.LIPSCHITZ)
    assert np.all(lip >= ex - 1e-12)
    np.testing.assert_allclose(worst_case_cvar_columns(x, 0.9, 0.3), emp + 0.3 / 0.1)
    np.testing.assert_allclose(worst_case_cvar_columns(x, 0.9, 1e3, support=(lo, hi)), hi)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 30),
    beta=st.floats(0.01, 0.99),
    eps=st.floats(0.0, 2.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_columns_properties(n: int, beta: float, eps: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    hi = x.max(axis=0) + rng.uniform(0.0, 2.0, size=3)
    sup = (np.full(3, -np.inf), hi)
    v = worst_case_cvar_columns(x, beta, eps, support=sup)
    v2 = worst_case_cvar_columns(x, beta, eps * 1.5 + 0.01, support=sup)
    emp = worst_case_cvar_columns(x, beta, 0.0, support=sup)
    lip = worst_case_cvar_columns(x, beta, eps, support=sup, method=Reformulation.LIPSCHITZ)
    assert np.all(v >= emp - 1e-9)
    assert np.all(v2 >= v - 1e-9)
    assert np.all(v <= lip + 1e-9)
    assert np.all(v <= hi + 1e-9)
