"""The joint target's conformal calibration: the statistics, the scan, the plan it picks.

The statistical parts are checked against what they promise on synthetic data where the
truth is known (a uniform score, Bernoulli losses), so that a wrong threshold, a flipped
inequality or a p-value in the wrong tail fails here, not only in the benchmark.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from wdrmpc.config import Guarantee
from wdrmpc.joint import (
    crc_allowed_loss,
    first_feasible,
    hb_p_value,
    knob_candidates,
    min_confident_days,
    min_marginal_days,
    scan,
)
from wdrmpc.joint._conformal import Knob


def test_conformal_threshold_and_day_counts() -> None:
    # (n + 1)(1 - beta) - 1 over n: 30 days at beta 0.95 allow a mean loss of 0.55/30
    assert crc_allowed_loss(30, 0.95) == pytest.approx(0.55 / 30)
    assert crc_allowed_loss(19, 0.95) == 0.0  # exactly one "free" day: no loss allowed
    assert crc_allowed_loss(10, 0.95) < 0
    assert min_marginal_days(0.95) == 19
    assert min_marginal_days(0.9) == 9
    # beta^n <= 1 - confidence: 0.95^45 = 0.0994, 0.95^44 = 0.1047
    assert min_confident_days(0.95, 0.9) == 45
    assert hb_p_value(0.0, 45, 0.05) <= 0.1 < hb_p_value(0.0, 44, 0.05)


def test_hb_p_value_is_valid_at_the_null_boundary() -> None:
    """Under ``E L = alpha`` (the boundary of H0) the p-value is at most delta with
    probability at most delta: Bernoulli and uniform-scaled losses, 4000 draws each."""
    rng = np.random.default_rng(0)
    alpha, delta, n = 0.1, 0.1, 60
    for draw in (lambda: (rng.random(n) < alpha).astype(float),
                 lambda: rng.random(n) * 2 * alpha):  # mean alpha, values in [0, 2 alpha]
        rej = np.mean([hb_p_value(float(draw().mean()), n, alpha) <= delta
                       for _ in range(4000)])
        assert rej <= delta + 3 * math.sqrt(delta * (1 - delta) / 4000)
    # and it has power: a loss well below alpha is rejected
    assert hb_p_value(0.01, 200, 0.1) < 1e-6


def _synthetic_scan(rng: np.random.Generator, n: int, beta: float, grid: np.ndarray,
                    guarantee: Guarantee, delta: float = 0.1) -> tuple[float, float]:
    """One training draw of a toy plan: a day fails at knob theta when its score (uniform
    on [0, 1]) exceeds theta. Returns (chosen theta, its true failure probability)."""
    scores = rng.random(n)
    desc = grid[::-1]  # candidate 0 is the box (theta = 1: never fails)

    def losses_at(j: int) -> tuple[np.ndarray, int]:
        return (scores > desc[j]).astype(float), 0

    allowed = crc_allowed_loss(n, beta) if guarantee is Guarantee.MARGINAL else 1 - beta
    chosen = scan(losses_at, desc.size, guarantee=guarantee, allowed=allowed,
                  alpha=1 - beta, delta=delta).chosen
    theta = float(desc[chosen])
    return theta, 1.0 - theta


def test_marginal_scan_holds_beta_on_average_and_not_much_more() -> None:
    """Conformal risk control: mean failure over draws <= 1 - beta, and close to it."""
    rng = np.random.default_rng(1)
    grid = np.linspace(0.0, 1.0, 401)
    fails = np.array([_synthetic_scan(rng, 30, 0.9, grid, Guarantee.MARGINAL)[1]
                      for _ in range(3000)])
    assert fails.mean() <= 0.1 + 3 * fails.std() / math.sqrt(fails.size)
    assert fails.mean() >= 0.1 - 1 / 31 - 0.01  # the order statistic's slack is 1/(n+1)


def test_confident_scan_holds_beta_on_the_asked_share_of_draws() -> None:
    rng = np.random.default_rng(2)
    grid = np.linspace(0.0, 1.0, 201)
    fails = np.array([_synthetic_scan(rng, 100, 0.9, grid, Guarantee.CONFIDENT, delta=0.2)[1]
                      for _ in range(2000)])
    share_ok = np.mean(fails <= 0.1)
    assert share_ok >= 0.8 - 3 * math.sqrt(0.16 / fails.size)


def test_scan_stops_at_the_first_failure_and_scores_the_box() -> None:
    """The box is scored like every candidate (issue #34, item 4), first."""
    seen: list[int] = []

    def losses_at(j: int) -> tuple[np.ndarray, int]:
        seen.append(j)
        return np.full(10, 0.0 if j < 3 else 1.0), 0

    res = scan(losses_at, 8, guarantee=Guarantee.MARGINAL, allowed=0.01, alpha=0.05,
               delta=0.1)
    assert res.chosen == 2
    assert res.certified
    assert seen == [0, 1, 2, 3]
    assert res.losses[0] == 0.0
    assert res.losses[3] == 1.0
    assert math.isnan(res.losses[4])


def test_a_box_that_fails_is_not_certified() -> None:
    """A box whose loss is not zero fails the test like any candidate: nothing is
    certified, and the box (the most conservative feasible plan) is what is left."""
    res = scan(lambda j: (np.full(10, 0.1), 0), 5, guarantee=Guarantee.MARGINAL,
               allowed=0.01, alpha=0.05, delta=0.1)
    assert res.chosen == 0
    assert not res.certified
    assert res.losses[0] == pytest.approx(0.1)


def test_scan_refuses_a_guarantee_given_as_its_string() -> None:
    with pytest.raises(ValueError, match="guarantee"):
        scan(lambda j: (np.zeros(3), 0), 3, guarantee="marginal",  # type: ignore[arg-type]
             allowed=0.1, alpha=0.05, delta=0.1)


def test_marginal_losses_are_monotonised_from_the_box() -> None:
    """A candidate looser than one that failed a day inherits that day's failure."""
    def losses_at(j: int) -> tuple[np.ndarray, int]:
        day = np.zeros(20)
        day[0] = 1.0 if j == 1 else 0.0  # fails at the conservative end only
        return day, 0

    losses = scan(losses_at, 4, guarantee=Guarantee.MARGINAL, allowed=0.1,
                  alpha=0.05, delta=0.1).losses
    assert losses[0] == 0.0
    assert losses[1] == losses[2] == losses[3] == pytest.approx(0.05)


def test_knob_candidates_run_from_the_box_to_the_per_row_plan() -> None:
    rng = np.random.default_rng(3)
    xi = rng.normal(0, 0.05, size=(30, 4, 2))
    knob, cands = knob_candidates(xi, 0.95, None)
    assert knob is Knob.RADIUS
    assert cands[0].is_box
    radii = [c.epsilon for c in cands[1:]]
    assert radii == sorted(radii, reverse=True)
    assert radii[-1] == 0.0
    assert {c.level for c in cands[1:]} == {0.05}
    knob, cands = knob_candidates(xi, 0.9, 0.002)
    levels = [c.level for c in cands]
    assert knob is Knob.LEVEL
    assert levels[0] == 0.0
    assert levels[-1] == pytest.approx(0.1)
    assert levels == sorted(levels)
    assert {c.epsilon for c in cands} == {0.002}


# --------------------------------------------------------------------------- the real plan
@pytest.fixture(scope="module")
def short_38():
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config
    from wdrmpc.network import load_network

    cfg = with_overrides(load_config("paper-38bus"), periods=4, horizon=4, seed=3)
    net = load_network(cfg.case)
    return cfg, net, from_config(cfg, np.random.default_rng(cfg.seed))


@pytest.mark.parametrize("joint_rows", ["shared", "per-candidate"])
def test_calibration_never_reads_the_test_days(short_38, joint_rows: str) -> None:
    from wdrmpc.joint import JointPlanner, calibrate_knob

    cfg, net, data = short_38
    cfg = dataclasses.replace(cfg, solver=dataclasses.replace(cfg.solver, joint_rows=joint_rows))
    other = dataclasses.replace(data, pv_errors_test=np.zeros_like(data.pv_errors_test) + 0.3)
    a = calibrate_knob(JointPlanner(cfg, net, data), beta=0.9)
    b = calibrate_knob(JointPlanner(cfg, net, other), beta=0.9)
    assert a.chosen == b.chosen
    assert a.losses == pytest.approx(b.losses, nan_ok=True)


def test_a_higher_beta_buys_a_costlier_plan(short_38) -> None:
    from wdrmpc.joint import JointPlanner, calibrate_knob, per_row_allocation

    cfg, net, data = short_38
    planner = JointPlanner(cfg, net, data)
    costs = []
    for beta in (0.8, 0.9):  # 15 calibration days: enough for both (9 needed at 0.9)
        cal = calibrate_knob(planner, beta=beta)
        cand = cal.candidate
        assert not cand.is_box
        assert cal.certified
        fit = cal.planner
        loop = fit.run(per_row_allocation(fit, cand.level, cand.epsilon, beta),
                       cand.epsilon, cal.plan_data)
        costs.append(loop.applied_cost()["total"])
    assert costs[1] > costs[0]


def test_confident_on_few_days_is_the_box_with_the_numbers(short_38) -> None:
    from wdrmpc.joint import JointPlanner, calibrate_knob

    cfg, net, data = short_38  # 30 training days: 20 calibrate, 45 would be needed
    cal = calibrate_knob(JointPlanner(cfg, net, data), beta=0.95,
                         guarantee=Guarantee.CONFIDENT)
    assert cal.candidate.is_box
    assert not cal.certified
    assert cal.plan_data.pv_errors_train.shape[0] == cal.fit_days == 10
    assert "needs at least 45 calibration days" in cal.box_reason
    assert "30 training days give 20" in cal.box_reason
    assert "68 training days at this share" in cal.box_reason  # 45 / (2/3)
    assert not math.isnan(cal.losses[0])  # the box is scored all the same


def test_confident_plan_is_deployed_from_its_fit_days(short_38) -> None:
    """At beta 0.8 twenty calibration days can certify (0.8^20 = 0.012 <= 0.1): the
    deployed plan is the one planned on the ten fit days, evaluated against their
    forecast."""
    from wdrmpc.joint import JointPlanner, calibrate_knob

    cfg, net, data = short_38
    cal = calibrate_knob(JointPlanner(cfg, net, data), beta=0.8,
                         guarantee=Guarantee.CONFIDENT)
    assert not cal.candidate.is_box
    assert np.nanmin(cal.p_values[1 : cal.chosen + 1]) <= 0.1
    pd = cal.plan_data
    assert pd.pv_errors_train.shape[0] == cal.fit_days == 10
    actual = data.pv_forecast_mw[None] + data.pv_errors_test
    np.testing.assert_allclose(pd.pv_forecast_mw[None] + pd.pv_errors_test, actual)


@pytest.mark.parametrize(("key", "value", "match"), [
    ("guarantee", "pac", "risk.guarantee"),
    ("confidence", 1.5, "risk.confidence"),
    ("confidence", float("nan"), "risk.confidence"),
])
def test_bad_guarantee_settings_are_named(key, value, match) -> None:
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.errors import ConfigError

    with pytest.raises(ConfigError, match=match):
        with_overrides(load_config("paper-38bus"), **{key: value})


def test_confident_needs_the_conformal_calibration() -> None:
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.errors import ConfigError

    with pytest.raises(ConfigError, match="makes no confident promise"):
        with_overrides(load_config("paper-38bus"), guarantee="confident",
                       allocation="bonferroni")


def test_a_joint_run_checkpoints_and_resumes(tmp_path) -> None:
    """The final loop of the joint target runs through closed_loop: periods.json is
    written, and a rerun into the same folder resumes with the same plan and cost."""
    import wdrmpc

    kw = dict(periods=3, horizon=3, tests=50, rounds=1, ac_scenarios=0)
    seen: list[tuple[int, int]] = []
    first = wdrmpc.run("paper-38bus", out=tmp_path, calibration_progress=lambda j, n:
                       seen.append((j, n)), **kw)
    assert (tmp_path / "periods.json").is_file()
    assert seen
    assert seen[0][0] == 0  # the box, scored first
    assert all(n == seen[0][1] for _, n in seen)
    again = wdrmpc.run("paper-38bus", out=tmp_path, **kw)
    assert again.loop.resumed_from == 3
    assert again.summary.cost.total == pytest.approx(first.summary.cost.total, rel=1e-12)


def test_scan_passes_over_candidates_the_grid_cannot_carry() -> None:
    """Plans too conservative for the grid's limits (soft periods) are skipped, and the
    running maximum starts at the first feasible candidate: their failures do not make
    the looser, feasible candidates fail."""
    def losses_at(j: int) -> tuple[np.ndarray, int]:
        if j <= 2:  # soft: the slack violates the limits on every day
            return np.ones(20), 3
        return np.zeros(20) if j < 6 else np.ones(20), 0

    res = scan(losses_at, 8, guarantee=Guarantee.MARGINAL, allowed=0.01, alpha=0.05,
               delta=0.1)
    assert res.chosen == 5
    assert res.certified
    assert res.soft == 9  # the box, then 1 and 2 on the bisection's way
    assert res.start == 3
    assert res.losses[0] == res.losses[1] == res.losses[2] == 1.0
    assert res.losses[3] == 0.0


@pytest.mark.parametrize("start", [None, 1, 2, 5, 7])
def test_first_feasible_bisects_to_the_first_candidate_the_grid_carries(
        start: int | None) -> None:
    """The first feasible candidate found by bisection is the one a walk from the box
    finds, for monotone feasibility, asking 2 + log2(n) candidates at most instead of all."""
    asked: list[int] = []

    def soft_at(j: int) -> bool:
        asked.append(j)
        return start is None or j < start

    assert first_feasible(soft_at, 8) == start
    assert len(set(asked)) <= 2 + math.ceil(math.log2(8 - 2))
    assert asked[0] == 1


def test_too_few_days_suggests_only_what_the_history_holds() -> None:
    """Issue #34, item 8: a day count is suggested only where the PV history (training
    plus test days) holds it with a test day left; otherwise the words say so and name
    a lower confidence or beta, or the marginal guarantee."""
    from wdrmpc.joint._uncertified import short_reason

    # beta 0.99 at confidence 0.9 needs 230 calibration days: 460 training days at half
    conf = {"beta": 0.99, "confidence": 0.9, "n_days": 30, "n_cal": 15, "share": 0.5}
    words = short_reason(Guarantee.CONFIDENT, **conf, n_test=335)
    assert words is not None
    assert "460 training days at this share" not in words  # no suggestion of it
    assert "fewer than the 460 training days this share needs plus a test day" in words
    assert "the PV history holds 365 days (30 training, 335 test)" in words
    assert "lower risk.confidence or beta, or use risk.guarantee = 'marginal' (it needs 99 " \
           "calibration days" in words
    # 460 training days and a test day fit a history of 461 days, not one of 460
    assert "460 training days at this share" in short_reason(
        Guarantee.CONFIDENT, **conf, n_test=431)
    assert "460 training days at" not in short_reason(Guarantee.CONFIDENT, **conf, n_test=430)
    # the marginal guarantee at beta 0.99 needs 99 calibration days, 149 training days
    marg = {"beta": 0.99, "confidence": 0.9, "n_days": 30, "n_cal": 20, "share": 2 / 3}
    short = short_reason(Guarantee.MARGINAL, **marg, n_test=60)
    assert short is not None
    assert "149 training days at this share" not in short
    assert "risk.calibration_share >=" not in short  # 99 of 30 days: no share can
    assert "the PV history holds 90 days" in short
    assert "lower beta, or give the PV history more months (data.pv_months)" in short
    assert "149 training days at this share" in short_reason(Guarantee.MARGINAL, **marg,
                                                             n_test=335)
    # a share that fits the days at hand is suggested whatever the history
    few = short_reason(Guarantee.MARGINAL, beta=0.95, confidence=0.9, n_days=30, n_cal=15,
                        share=0.5, n_test=5)
    assert few is not None
    assert "risk.calibration_share >= 0.64 with these 30 days" in few
    assert "38 training days at" not in few
