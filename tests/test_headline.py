"""The results the README and the docs state, pinned (issue 17, item 1).

Each documented reliability must lie in the run's own 95 % interval (``interval95``, the
Wilson interval, each side its own width: not the larger side ``ci95`` both ways): the interval
comes from the sampling error (the independent draws: about the 62 held-out PV days for
the PV-driven families and the joint, see :func:`wdrmpc.evaluation.evaluate`), not from
the value seen, so a change that moves a
result by more than its sampling error fails here. Costs are deterministic for a seed
and are pinned to the digits the docs print. When a documented result changes on purpose,
the doc and this file change in the same commit.
"""

from __future__ import annotations

import pytest

import wdrmpc

#: README "At a glance" and docs/formulation.md ("What the results say"): the paper's
#: per-row reading at three radii (seed 0, 12 periods): joint reliability and cost ($)
PER_ROW = {0.001: (0.789, 1027.9), 0.01: (0.953, 1084.8), 0.03: (1.000, 1220.0)}


def _run(**kw):
    return wdrmpc.run("paper-38bus", tests=2000, rounds=2, **kw)


@pytest.mark.parametrize("epsilon", sorted(PER_ROW))
def test_per_row_reading_at_the_documented_radii(epsilon: float) -> None:
    joint_doc, cost_doc = PER_ROW[epsilon]
    s = _run(target="individual", epsilon=epsilon).summary
    rel = s.reliability
    lo, hi = rel.interval95["joint"]  # the run's own 95 % interval holds the documented rate
    assert lo - 1e-3 <= joint_doc <= hi + 1e-3
    assert s.cost.total == pytest.approx(cost_doc, abs=0.05)
    assert not s.periods.soft
    if epsilon == 0.001:
        # "all of the shortfall at the DG limits": the other families hold in every test
        assert rel.soc == rel.charging_power == rel.voltage == 1.0
        assert rel.generator == rel.joint


def test_default_run_of_the_joint_target() -> None:
    """README / docs/reliability.md: the default run (joint target, marginal guarantee:
    split conformal risk control, 20 of the 30 training days calibrate, the plan fitted
    on the other 10 deployed) at seed 0: the calibration certifies a radius (no failing
    calibration day: 20 days at beta 0.95 allow none), the plan costs between the
    per-row run (1027.9) and the box (1065.0) and holds 0.954 out of sample, all of the
    shortfall at the DG limits."""
    s = _run().summary
    rel, risk = s.reliability, s.risk
    assert risk.target == "joint"
    assert risk.guarantee == "marginal"
    assert risk.allocation["method"] == "conformal"
    assert risk.box is False
    cal = risk.calibration
    assert cal["certified"] is True
    assert (cal["calibration_days"], cal["fit_days"]) == (20, 10)
    assert cal["losses"][cal["chosen"]] <= cal["allowed_loss"]
    assert risk.planned_on_days == 10
    assert risk.estimate_joint == 1.0
    lo, hi = rel.interval95["joint"]
    assert lo - 1e-3 <= 0.954 <= hi + 1e-3
    assert rel.soc == rel.charging_power == rel.voltage == 1.0
    assert s.cost.total == pytest.approx(1054.24, abs=0.05)
    assert risk.epsilon_used == pytest.approx(0.00918, abs=5e-6)
    assert not s.periods.soft


def test_ac_voltages_of_the_documented_run() -> None:
    """docs/formulation.md item 12: with the AC-loss margin the AC voltage reliability is
    1.000 and the lowest AC voltage 0.9515 p.u. (38-bus, per-row reading)."""
    from wdrmpc.evaluation import ac_validate

    r = _run(target="individual", epsilon=0.001)
    ac = ac_validate(r, n_scenarios=2000, rng=0)
    # 2000 scenarios: a rate of 1 has a one-sided 95 % bound of 1 - 3/2000
    assert ac.reliability_ac >= 1 - 3 / 2000
    assert ac.v_ac_min_pu == pytest.approx(0.9515, abs=5e-4)
