"""Esfahani-Kuhn LP (worst_case_expectation / worst_case_cvar) vs the primal transport LP."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from test_dro_reference import candidates_box, primal_cvar_lp, primal_expectation_lp
from wdrmpc.config import Reformulation
from wdrmpc.dro import (
    empirical_cvar,
    worst_case_cvar,
    worst_case_cvar_batch,
    worst_case_expectation,
)


def _instance(seed: int, d: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, size=(n, d))
    lo = -rng.uniform(1.0, 2.0, size=d)
    hi = rng.uniform(1.0, 2.0, size=d)
    return x, lo, hi


@pytest.mark.parametrize("seed", range(8))
def test_worst_case_cvar_exact_matches_primal(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    d = int(rng.integers(1, 4))
    x, lo, hi = _instance(seed, d, int(rng.integers(4, 15)))
    c = rng.normal(size=d)
    beta = float(rng.uniform(0.5, 0.95))
    eps = float(rng.uniform(0.0, 1.0))
    got = worst_case_cvar(x, c, beta, eps, support=(lo, hi))
    ref = primal_cvar_lp(x, c, beta, eps, candidates_box(x, c, lo, hi))
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-7)
    lip = worst_case_cvar(x, c, beta, eps, support=(lo, hi), method=Reformulation.LIPSCHITZ)
    assert lip >= got - 1e-8


def _pieces_candidates(x: np.ndarray, a: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.unique(np.vstack([candidates_box(x, aj, lo, hi) for aj in a]), axis=0)


@pytest.mark.parametrize("seed", range(6))
def test_worst_case_expectation_exact_matches_primal(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    d, j = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    x, lo, hi = _instance(seed, d, int(rng.integers(3, 12)))
    a, b = rng.normal(size=(j, d)), rng.normal(size=j)
    eps = float(rng.uniform(0.0, 1.0))
    got = worst_case_expectation(a, b, x, eps, support=(lo, hi))
    ref = primal_expectation_lp(x, a, b, eps, _pieces_candidates(x, a, lo, hi))
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-7)
    lip = worst_case_expectation(a, b, x, eps, support=(lo, hi), method=Reformulation.LIPSCHITZ)
    assert lip >= got - 1e-8


def test_limits_d_dimensional() -> None:
    x, lo, hi = _instance(3, 3, 20)
    c = np.array([1.0, -2.0, 0.5])
    emp = empirical_cvar(x @ c, 0.9)
    np.testing.assert_allclose(worst_case_cvar(x, c, 0.9, 0.0, support=(lo, hi)), emp, atol=1e-9)
    # unbounded support: exact == Lipschitz
    np.testing.assert_allclose(worst_case_cvar(x, c, 0.9, 0.2), emp + 0.2 * 2.0 / 0.1, rtol=1e-12)
    # half-bounded support (only hi finite) still runs the LP and stays <= Lipschitz
    half = worst_case_cvar(x, c, 0.9, 0.2, support=(np.full(3, -np.inf), hi))
    assert half <= emp + 0.2 * 2.0 / 0.1 + 1e-9
    # huge radius: the support's worst case max_{box} c^T xi
    box_max = float(np.sum(np.where(c > 0, c * hi, c * lo)))
    np.testing.assert_allclose(
        worst_case_cvar(x, c, 0.9, 1e3, support=(lo, hi)), box_max, rtol=1e-7
    )


def test_batch_matches_single() -> None:
    x, lo, hi = _instance(5, 3, 15)
    cm = np.random.default_rng(5).normal(size=(4, 3))
    cm[2] = 0.0
    for method in (Reformulation.EXACT, Reformulation.LIPSCHITZ):
        batch = worst_case_cvar_batch(x, cm, 0.8, 0.3, support=(lo, hi), method=method)
        single = [worst_case_cvar(x, c, 0.8, 0.3, support=(lo, hi), method=method) for c in cm]
        np.testing.assert_allclose(batch, single, rtol=1e-7, atol=1e-9)


def test_batch_exact_1d_negative_direction() -> None:
    x, lo, hi = _instance(6, 1, 15)
    cm = np.array([[2.0], [-1.5], [0.0]])
    got = worst_case_cvar_batch(x, cm, 0.8, 0.3, support=(lo, hi), method=Reformulation.EXACT)
    ref = [primal_cvar_lp(x, c, 0.8, 0.3, candidates_box(x, c, lo, hi)) for c in cm]
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(1, 12),
    d=st.integers(1, 3),
    beta=st.floats(0.05, 0.95),
    eps=st.floats(0.0, 1.5),
    seed=st.integers(0, 2**31 - 1),
)
def test_cvar_monotone_and_bounded(n: int, d: int, beta: float, eps: float, seed: int) -> None:
    x, lo, hi = _instance(seed, d, n)
    c = np.random.default_rng(seed).normal(size=d)
    sup = (lo, hi)
    v = worst_case_cvar(x, c, beta, eps, support=sup)
    assert v >= empirical_cvar(x @ c, beta) - 1e-7
    assert worst_case_cvar(x, c, beta, eps + 0.3, support=sup) >= v - 1e-7
    assert worst_case_cvar(x, c, min(beta + 0.04, 0.99), eps, support=sup) >= v - 1e-7
    assert v <= worst_case_cvar(x, c, beta, eps, support=sup, method=Reformulation.LIPSCHITZ) + 1e-7
    assert v <= float(np.sum(np.where(c > 0, c * hi, c * lo))) + 1e-7
