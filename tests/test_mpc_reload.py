"""The warm reload path (model reloaded with its basis) gives the cold solution."""

from __future__ import annotations

import numpy as np
import pytest

from wdrmpc.config import load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.mpc import Stage2Model, build_dr, build_spec, run_stage1
from wdrmpc.network import load_network


@pytest.mark.parametrize("formulation", ["lipschitz", "projected"])
def test_reload_with_basis_matches_cold(formulation: str) -> None:
    cfg = with_overrides(load_config("paper-38bus"), target="individual", epsilon=0.001,
                         formulation=formulation, horizon=5,
                         periods=4, static_samples=8)
    data = from_config(cfg, np.random.default_rng(0))
    s1 = run_stage1(cfg, data)
    spec = build_spec(cfg, load_network(cfg.case), data, s1.sets)
    dr = build_dr(cfg, spec, data)
    # max_coeff_changes=0: every warm period reloads the model with its basis
    warm = Stage2Model(spec, dr, max_coeff_changes=0)  # type: ignore[arg-type]
    soc = np.array([s.soc_init_mwh for s in cfg.stations])
    for t0 in range(cfg.time.periods):
        a = warm.solve(t0, soc)
        b = Stage2Model(spec, dr).solve(t0, soc, warm=False)  # type: ignore[arg-type]
        assert a.objective == pytest.approx(b.objective, rel=1e-8, abs=1e-8)
        np.testing.assert_allclose(a.applied["pb"], b.applied["pb"], atol=1e-7)
        soc = a.applied["soc_next"]
