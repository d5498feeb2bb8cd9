"""The built-in scenario ieee123: single-phase PV units and stations on all three phases of
the IEEE 123-node feeder, its own daily load shape, feasible by the pre-flight check."""

from __future__ import annotations

import numpy as np
import pytest

from feeder_files import require_feeders

require_feeders()

from wdrmpc.config import config_from_dict, config_to_dict, load_config  # noqa: E402
from wdrmpc.data import from_config  # noqa: E402
from wdrmpc.errors import DataError  # noqa: E402
from wdrmpc.network import daily_load_shape  # noqa: E402


def test_ieee123_has_single_phase_devices_on_every_phase() -> None:
    cfg = load_config("ieee123")
    assert cfg.case == "ieee123"
    assert {s.phase for s in cfg.stations} == {"a", "b", "c"}
    assert len({s.bus for s in cfg.stations}) == len(cfg.stations) >= 3
    assert {p.phase for p in cfg.pv} == {"a", "b", "c"}
    assert cfg.grid.voltage_margin_pu >= 0.004  # what the AC check measured at 0.002
    assert cfg.risk.target.value == "joint"  # the default target, as every built-in


def test_feeder_demand_is_the_feeders_own_load_shape() -> None:
    """``data.demand = "feeder"``: OpenDSS's 'default' daily shape of IEEE 123's loads by
    hour of day from start_hour 8, normalised by its peak (1.0 at 16:00)."""
    cfg = load_config("ieee123")
    shape = daily_load_shape("ieee123")
    assert shape.shape == (24,)
    assert shape[16] == 1.0
    assert shape[3] == pytest.approx(0.5833)
    data = from_config(cfg, np.random.default_rng(0))
    hours = (8 + np.arange(cfg.time.periods + cfg.time.horizon)) % 24
    np.testing.assert_allclose(data.demand_multiplier, shape[hours] / shape.max(), rtol=1e-12)


def test_feeder_demand_on_a_single_phase_case_is_named() -> None:
    d = config_to_dict(load_config("paper-38bus"))
    d["data"]["demand"] = "feeder"
    with pytest.raises(DataError, match=r"data.demand = 'feeder' .* case 'case38si' is not"):
        from_config(config_from_dict(d), np.random.default_rng(0))


def test_ieee123_is_feasible_by_the_preflight_check() -> None:
    from wdrmpc.preflight import check

    report = check("ieee123", fixes=False)
    assert report.feasible, report.lines()
    assert report.infeasible_periods == ()


@pytest.mark.slow
def test_ieee123_under_the_joint_target_says_what_it_certified() -> None:
    """Under the joint target (about a minute): no soft period and a plan below the box.
    The feeder's own loads unbalance buses 29, 30 and 250 by 1.96 %, so at the default 2 %
    unbalance limit the plans curtail whole single-phase PV units; the built-in's 3 %
    (ANSI C84.1) leaves the DGs the recourse. Under the split marginal guarantee (10 fit
    days, 20 calibrating) the first feasible level fails 0.1 of the calibration days
    (measured 2026-12-25): the run certifies nothing, says so, and deploys the
    best-scoring plan it evaluated, whose held-out loss is no worse than the per-row
    plan's (under the cross-validated calibration, before, the held-out days held beta)."""
    import wdrmpc

    cfg = load_config("ieee123")
    assert cfg.grid.voltage_unbalance_max_pu == 0.03
    s = wdrmpc.run(cfg, tests=500, rounds=1, ac_scenarios=0).summary
    assert not s.periods.soft
    assert not s.risk.box
    cal = s.risk.calibration
    if cal["certified"]:
        assert s.risk.estimate_joint >= cfg.risk.beta
    else:
        assert "no candidate can be certified" in s.risk.warning
        assert cal["promise"].startswith("no guarantee")
        per_row = cal["losses"][-1]
        assert per_row is not None
        assert cal["losses"][cal["chosen"]] <= per_row
    assert s.reliability.voltage_unbalance == 1.0
