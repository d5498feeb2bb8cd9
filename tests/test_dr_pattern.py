"""The per-sample DR rows' matrix pattern: the union of every slot's entries, placed at a
step's rows and columns (the model is built on it once and each slot's values fill it)."""

from __future__ import annotations

import numpy as np
import pytest

from wdrmpc.config import Reformulation
from wdrmpc.mpc import PerSampleDR, StepCols


@pytest.mark.parametrize("method", [Reformulation.EXACT, Reformulation.LIPSCHITZ])
def test_pattern_is_the_sorted_union_of_every_slots_entries(method: Reformulation) -> None:
    rng = np.random.default_rng(3)
    n_rows, n_rule, n_gen, d, n, h = 3, 4, 2, 2, 6, 4
    m_rule = rng.normal(size=(n_rows, n_rule))
    m_rule[rng.random(m_rule.shape) < 0.3] = 0.0  # slots whose rows differ in sparsity
    samples = rng.normal(scale=0.05, size=(n, h, d))
    samples[:, 0, :] = 0.0  # a slot with no error: fewer entries than the others
    support = (np.full((h, d), -0.2), np.full((h, d), 0.2))
    dr = PerSampleDR(m_rule=m_rule, m_res=rng.normal(size=(n_rows, d)), samples=samples,
                     support=support, beta=0.9, epsilon=0.01, method=method, n_gen=n_gen)
    start = iter(range(100, 1000))
    cols = StepCols(alpha=np.array([next(start) for _ in range(n_rule)]),
                    u_v=np.arange(10, 10 + n_rows), d_v=np.arange(20, 20 + n_rows),
                    u_g=np.arange(30, 30 + n_gen), d_g=np.arange(40, 40 + n_gen))
    row0, aux0 = 7, 500
    union: set[tuple[int, int]] = set()
    for t in range(h):
        e = dr.entries(t, cols, row0, aux0)
        assert e.rows.min() >= row0
        assert e.rows.max() < row0 + dr.rows_per_step
        union.update(zip(e.rows.tolist(), e.cols.tolist(), strict=True))
    first = dr.entries(0, cols, row0, aux0)
    assert len(union) > first.rows.size  # the union is not slot 0's pattern
    p = dr.pattern(cols, row0, aux0)
    assert list(zip(p.rows.tolist(), p.cols.tolist(), strict=True)) == sorted(union)
    assert not p.vals.any()
    assert dr.pattern(cols, row0 + 1, aux0).rows.tolist() == (p.rows + 1).tolist()


def test_every_unit_states_every_hook_the_model_reads() -> None:
    """The DR-unit protocol's hooks have a value on every unit (the model never probes)."""
    from wdrmpc.mpc import build_projected_dr
    from wdrmpc.mpc._dr import NoDR

    rng = np.random.default_rng(4)
    m_rule, m_res = rng.uniform(0.0, 0.1, size=(2, 3)), rng.uniform(0.0, 0.1, size=(2, 2))
    samples = rng.normal(scale=0.05, size=(5, 2, 2))
    support = (np.full((2, 2), -0.2), np.full((2, 2), 0.2))
    kw = dict(m_rule=m_rule, m_res=m_res, samples=samples, support=support, beta=0.9,
              epsilon=0.01, n_gen=2)
    per_sample = PerSampleDR(method=Reformulation.LIPSCHITZ, **kw)  # type: ignore[arg-type]
    projected = build_projected_dr(method=Reformulation.LIPSCHITZ, **kw)  # type: ignore[arg-type]
    for unit in (NoDR(), per_sample):
        assert unit.fixed_pattern is False
        assert unit.uses_m is False
        assert unit.keep is None
        assert unit.m_bounds() is None
    assert projected.fixed_pattern is True
    assert projected.uses_m is True
    assert projected.keep.shape[0] == 2
    lo, hi = projected.m_bounds()
    np.testing.assert_array_equal(lo, m_rule.min(axis=1))
    np.testing.assert_array_equal(hi, m_rule.max(axis=1))
    with pytest.raises(ValueError, match="method"):
        PerSampleDR(method="lipschitz", **kw)  # type: ignore[arg-type]
