"""Each guarantee's promise, checked where the truth is known (issue #34, item 7).

* The Hoeffding-Bentkus p-value is super-uniform: its rejection probability at the null's
  boundary is computed *exactly*, by enumerating the Binomial(n, alpha) outcomes of
  Bernoulli losses, over a grid of (n, alpha, delta). A p-value with the binomial tail one
  step short fails this; the factor e cannot be caught this way (the binomial CDF of a
  binomial count is super-uniform by itself), so the formula is also pinned to its
  definition (Bates et al. 2021, Proposition 3).
* The scan's statistical core on a synthetic plan family with a known failure curve
  (block losses, not Bernoulli; a soft region at the box end): the marginal rule's mean
  true risk over many draws is at most ``1 - beta``; the confident rule's true risk is at
  most ``1 - beta`` on at least ``confidence`` of the draws.
* A toy plan that moves with the number of days it is fitted on: the cross-validated
  calibration, which deploys the plan refitted on all days, misses ``beta`` by far while
  its fold estimate looks fine (what its label warns of), where the split marginal
  calibration holds; and the fold-stability diagnostic shows the gap.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from wdrmpc.config import Guarantee
from wdrmpc.joint import (
    Candidate,
    KnobCalibration,
    crc_allowed_loss,
    fold_stability,
    hb_p_value,
    scan,
)
from wdrmpc.joint._knob import Knob

GRID = [(n, a, d) for n in (10, 20, 30, 45, 60, 100, 200) for a in (0.01, 0.05, 0.1, 0.2)
        for d in (0.05, 0.1, 0.2)]


def _exact_rejection(n: int, alpha: float, delta: float) -> float:
    """P(p-value <= delta) for n Bernoulli(alpha) losses, summed over every count."""
    pmf = stats.binom.pmf(np.arange(n + 1), n, alpha)
    return float(sum(pmf[k] for k in range(n + 1) if hb_p_value(k / n, n, alpha) <= delta))


def test_hb_p_value_is_super_uniform_exactly_over_a_grid() -> None:
    worst = max(_exact_rejection(n, a, d) - d for n, a, d in GRID)
    assert worst <= 1e-12, worst


@pytest.mark.parametrize(("mean", "n", "alpha"), [
    (0.0, 45, 0.05), (0.02, 100, 0.05), (0.05, 60, 0.1), (0.13, 200, 0.2), (0.3, 30, 0.2),
])
def test_hb_p_value_is_its_definition(mean: float, n: int, alpha: float) -> None:
    """``min(exp(-n h1(min(Lbar, alpha), alpha)), e P(Binom(n, alpha) <= ceil(n Lbar)))``,
    computed here independently (with the factor e and the full tail)."""
    r = min(mean, alpha)
    h1 = (r * math.log(r / alpha) if r > 0 else 0.0) + (1 - r) * math.log((1 - r) / (1 - alpha))
    want = min(math.exp(-n * h1), math.e * stats.binom.cdf(math.ceil(n * mean - 1e-9), n, alpha),
               1.0)
    assert hb_p_value(mean, n, alpha) == pytest.approx(want, rel=1e-12)


# --------------------------------------------------------------------------- a plan family
class Family:
    """A synthetic plan family with a known failure curve.

    Candidate ``j`` (0: the box) keeps a margin ``theta_j`` from 1 down to 0; a day has a
    severity ``s ~ U(0, 1)`` and each of its ``m`` sequences fails when
    ``s + 0.3 u > 1.3 theta_j`` (``u ~ U(0, 1)``): a day's loss is a share of its block,
    not a Bernoulli, and the box (``theta = 1``) never fails. The true risk ``R(j)`` is
    computed by quadrature. The first ``soft`` candidates, the box among them, are soft
    (the grid cannot carry them)."""

    def __init__(self, n_cand: int = 41, m: int = 6, soft: int = 0) -> None:
        self.theta = np.linspace(1.0, 0.0, n_cand)  # margin taken off: 1 = the box
        self.m, self.soft = m, soft
        s = (np.arange(4000) + 0.5) / 4000
        u = (np.arange(400) + 0.5) / 400
        self.risk = np.array([self._fails(s[:, None], u[None, :], j).mean()
                              for j in range(n_cand)])

    def _fails(self, s: np.ndarray, u: np.ndarray, j: int) -> np.ndarray:
        return s + 0.3 * u > 1.3 * self.theta[j]

    def draw(self, rng: np.random.Generator, n: int):  # -> losses_at
        s = rng.random(n)
        u = rng.random((n, self.m))

        def losses_at(j: int) -> tuple[np.ndarray, int]:
            if j < self.soft:
                return np.ones(n), 1
            return self._fails(s[:, None], u, j).mean(axis=1), 0

        return losses_at


@pytest.mark.parametrize(("n", "beta", "soft"), [(20, 0.9, 0), (30, 0.95, 0), (30, 0.9, 4)])
def test_marginal_rule_holds_beta_on_average_over_draws(n: int, beta: float, soft: int) -> None:
    """Conformal risk control (Angelopoulos et al. 2024, Theorem 1): the mean true risk
    of the certified candidate over draws is at most 1 - beta (within 3 Monte Carlo
    standard errors), and not far below it (the rule is not the box in disguise)."""
    fam = Family(soft=soft)
    assert fam.risk[0] == 0.0
    rng = np.random.default_rng(n + soft)
    risks = []
    for _ in range(3000):
        res = scan(fam.draw(rng, n), fam.theta.size, guarantee=Guarantee.MARGINAL,
                   allowed=crc_allowed_loss(n, beta), alpha=1 - beta, delta=0.1)
        risks.append(fam.risk[res.chosen] if res.certified else 0.0)
        assert res.start == soft
    r = np.array(risks)
    assert r.mean() <= 1 - beta + 3 * r.std() / math.sqrt(r.size)
    assert r.mean() >= 0.4 * (1 - beta)


def test_marginal_rule_without_its_correction_would_miss() -> None:
    """The same family with the naive rule (mean loss <= 1 - beta): its mean risk is
    above 1 - beta, so the check above can tell the two apart."""
    fam, n, beta = Family(), 20, 0.9
    rng = np.random.default_rng(7)
    r = np.array([fam.risk[scan(fam.draw(rng, n), fam.theta.size,
                                guarantee=Guarantee.MARGINAL, allowed=1 - beta,
                                alpha=1 - beta, delta=0.1).chosen] for _ in range(3000)])
    assert r.mean() > 1 - beta + 3 * r.std() / math.sqrt(r.size)


@pytest.mark.parametrize(("n", "beta", "confidence"), [(60, 0.9, 0.9), (100, 0.9, 0.8)])
def test_confident_rule_holds_beta_on_the_asked_share_of_draws(
        n: int, beta: float, confidence: float) -> None:
    """Learn then Test (Angelopoulos et al. 2021, Theorem 1): the certified candidate's
    true risk is at most 1 - beta on at least ``confidence`` of the draws."""
    fam = Family(n_cand=21)
    rng = np.random.default_rng(n)
    draws = 1500
    ok = 0
    for _ in range(draws):
        res = scan(fam.draw(rng, n), fam.theta.size, guarantee=Guarantee.CONFIDENT,
                   allowed=1 - beta, alpha=1 - beta, delta=1 - confidence)
        ok += bool(fam.risk[res.chosen] <= 1 - beta + 1e-12 or not res.certified)
    share = ok / draws
    assert share >= confidence - 3 * math.sqrt(confidence * (1 - confidence) / draws)


# --------------------------------------------------------------------------- unstable plan
def _toy_plan_risk(theta: float, fit_days: int, ref: int) -> float:
    """A plan that trusts more days sharply more: its margin shrinks with the days it is
    fitted on, so the day's failure chance is ``theta (fit_days / ref)^4`` (capped)."""
    return min(1.0, theta * (fit_days / ref) ** 4)


def test_cross_validated_estimate_misses_when_the_plan_moves_with_its_days() -> None:
    """Five folds of 30 days calibrate plans fitted on 24 days, and the plan refitted on
    all 30 is deployed: it fails 2.4 times as often as the folds say, so the mean risk
    over draws is far above 1 - beta, while the fold estimate holds it. The split marginal
    calibration deploys the plan it scored and holds."""
    n, beta, k = 30, 0.9, 5
    thetas = np.linspace(0.0, 0.5, 51)  # index 0: the box (theta 0, never fails)
    rng = np.random.default_rng(11)
    cv_risk, cv_estimate, split_risk = [], [], []
    ref, n_cal = n - n // k, 20  # the folds' fit days; the split: 10 fit, 20 calibrate
    for _ in range(1500):
        sev = rng.random(n)  # a day fails a plan whose risk is r when sev < r

        def cv_losses(j: int, sev: np.ndarray = sev) -> tuple[np.ndarray, int]:
            return (sev < _toy_plan_risk(thetas[j], ref, ref)).astype(float), 0

        res = scan(cv_losses, thetas.size, guarantee=Guarantee.CROSS_VALIDATED,
                   allowed=crc_allowed_loss(n, beta), alpha=1 - beta, delta=0.1)
        cv_risk.append(_toy_plan_risk(thetas[res.chosen], n, ref))  # refitted on all 30
        cv_estimate.append(_toy_plan_risk(thetas[res.chosen], ref, ref))  # what folds see
        def split_losses(j: int, cal: np.ndarray = sev[:n_cal]) -> tuple[np.ndarray, int]:
            return (cal < _toy_plan_risk(thetas[j], n - n_cal, ref)).astype(float), 0

        res = scan(split_losses, thetas.size, guarantee=Guarantee.MARGINAL,
                   allowed=crc_allowed_loss(n_cal, beta), alpha=1 - beta, delta=0.1)
        split_risk.append(_toy_plan_risk(thetas[res.chosen], n - n_cal, ref))
    se = np.std(cv_risk) / math.sqrt(len(cv_risk))
    assert np.mean(cv_estimate) <= 1 - beta  # the folds' own plans hold on average
    assert np.mean(cv_risk) > 1 - beta + 10 * se  # the deployed one does not
    assert np.mean(split_risk) <= 1 - beta + 3 * np.std(split_risk) / math.sqrt(1500)


def test_fold_stability_reports_the_spread_and_the_gap() -> None:
    """The diagnostic a cross-validated run records: the folds' held-out losses, and the
    largest relative gap of their planned costs and first-period setpoints to the
    deployed plan's."""
    def loop(cost: float, pg: list[float], pb: list[float]) -> SimpleNamespace:
        return SimpleNamespace(pg=np.array([pg, pg]), pb=np.array([pb, pb]),
                               applied_cost=lambda: {"total": cost})

    folds = ((0.0, (100.0, np.array([1.0, 0.5]))), (0.2, (110.0, np.array([1.2, 0.5]))),
             (0.1, (95.0, np.array([1.0, 0.4]))))
    cal = KnobCalibration(
        guarantee=Guarantee.CROSS_VALIDATED, knob=Knob.RADIUS, beta=0.9, confidence=None,
        candidates=(Candidate(0.0, 0.0), Candidate(0.1, 0.01)), losses=(0.0, 0.1),
        p_values=(math.nan, math.nan), chosen=1, allowed_loss=0.05, calibration_days=30,
        fit_days=24, sequences_per_day=3, folds=3, certified=True, fold_plans=folds)
    st = fold_stability(cal, loop(100.0, [1.0], [0.5]))
    assert st is not None
    assert st.fold_losses == (0.0, 0.2, 0.1)
    assert (st.fold_loss_min, st.fold_loss_max) == (0.0, 0.2)
    assert st.cost_gap == pytest.approx(0.1)
    assert st.dispatch_gap_mw == pytest.approx(0.2)
    assert "no finite-sample guarantee" in cal.promise
    split = KnobCalibration(**{**cal.__dict__, "guarantee": Guarantee.MARGINAL})
    assert fold_stability(split, loop(100.0, [1.0], [0.5])) is None
    assert "Theorem 1" in split.promise


def test_the_marginal_theorem_is_claimed_only_where_its_premise_holds() -> None:
    """Conformal risk control (Angelopoulos et al. 2024, Theorem 1) needs the most
    conservative candidate at loss <= 1 - beta on every day: only a box the grid carries,
    with a full-support tube, that held on every calibration day, gives it. A soft box
    (the high-PV grid), a box at the tube floor or a box failing a calibration day is
    named, and the run certifies nothing."""
    import numpy as np

    from wdrmpc.joint._uncertified import crc_premise

    held = np.zeros(20)
    assert crc_premise(0, held, 0.0, 0.05) is None
    soft = crc_premise(5, held, 0.0, 0.05)
    assert soft is not None
    assert "the grid cannot carry the box" in soft
    assert "Theorem 1" in soft
    floor = crc_premise(0, held, 0.01, 0.05)
    assert floor is not None
    assert "level 0.01" in floor
    failed = np.zeros(20)
    failed[3] = 0.2
    bad = crc_premise(0, failed, 0.0, 0.05)
    assert bad is not None
    assert "fails on 1 of 20 calibration days" in bad
