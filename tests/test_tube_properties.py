"""Property-based tests (hypothesis) of the tube bounds and error sets."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from wdrmpc.config import Method, Reformulation
from wdrmpc.tube import error_support, propagate_errors, tube_bounds

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
samples = arrays(np.float64, st.tuples(st.integers(1, 30), st.integers(1, 4)), elements=finite)
betas = st.floats(0.51, 0.99)
radii = st.floats(0.0, 1.0)


@settings(max_examples=60, deadline=None)
@given(x=samples, beta=betas, eps=radii, ref=st.sampled_from(list(Reformulation)))
def test_wdr_lo_le_mean_le_hi(x: np.ndarray, beta: float, eps: float, ref: Reformulation) -> None:
    lo, hi = tube_bounds(x, beta, eps, None, Method.WDR_MPC, ref)
    mean = x.mean(axis=0)
    assert np.all(lo <= mean + 1e-9)
    assert np.all(mean <= hi + 1e-9)


@settings(max_examples=60, deadline=None)
@given(x=samples, beta=betas, eps=radii, extra=st.floats(0.0, 1.0))
def test_wdr_monotone_in_epsilon_with_support(
    x: np.ndarray, beta: float, eps: float, extra: float
) -> None:
    sup = (x.min(axis=0) - 1.0, x.max(axis=0) + 1.0)
    lo1, hi1 = tube_bounds(x, beta, eps, sup, Method.WDR_MPC, Reformulation.EXACT)
    lo2, hi2 = tube_bounds(x, beta, eps + extra, sup, Method.WDR_MPC, Reformulation.EXACT)
    assert np.all(hi2 >= hi1 - 1e-9)
    assert np.all(lo2 <= lo1 + 1e-9)
    assert np.all(hi2 <= sup[1] + 1e-12)
    assert np.all(lo2 >= sup[0] - 1e-12)


@settings(max_examples=60, deadline=None)
@given(x=samples, b1=betas, b2=betas)
def test_bounds_monotone_in_beta(x: np.ndarray, b1: float, b2: float) -> None:
    lo_b, hi_b = min(b1, b2), max(b1, b2)
    for method in (Method.WDR_MPC, Method.SAA_MPC):
        lo1, hi1 = tube_bounds(x, lo_b, 0.01, None, method)
        lo2, hi2 = tube_bounds(x, hi_b, 0.01, None, method)
        assert np.all(lo1 <= hi1 + 1e-9)
        assert np.all(hi2 >= hi1 - 1e-9)
        assert np.all(lo2 <= lo1 + 1e-9)


@settings(max_examples=40, deadline=None)
@given(
    w=arrays(np.float64, st.tuples(st.integers(1, 10), st.integers(1, 6), st.integers(1, 3)),
             elements=st.floats(-1.0, 1.0)),
    a=st.floats(-0.99, 0.99),
)  # fmt: skip
def test_error_support_contains_propagated(w: np.ndarray, a: float) -> None:
    s = w.shape[2]
    e = propagate_errors(w, np.full(s, a))
    lo, hi = error_support(w.min(axis=0), w.max(axis=0), np.full(s, a))
    assert np.all(lo <= hi)
    assert np.all(e >= lo - 1e-9)
    assert np.all(e <= hi + 1e-9)
