"""What a run says about its promise (issue #34, items 1-4): the setting of the split is
validated, the run's table names the promise in words, a cross-validated run prints its
stability diagnostic, and a forced box says why with the numbers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wdrmpc.cli import app

SHORT = ["--periods", "2", "--horizon", "3", "--tests", "50", "--rounds", "1", "--no-ac",
         "--no-check"]


@pytest.mark.parametrize("value", [0.0, 1.0, 1.2, math.nan])
def test_a_bad_calibration_share_is_named(value: float) -> None:
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.errors import ConfigError

    with pytest.raises(ConfigError, match="risk.calibration_share"):
        with_overrides(load_config("paper-38bus"), calibration_share=value)


def test_the_default_splits_two_thirds_to_calibrate() -> None:
    from wdrmpc.config import Guarantee, load_config

    risk = load_config("paper-38bus").risk
    assert risk.guarantee is Guarantee.MARGINAL
    assert risk.calibration_share == pytest.approx(2 / 3)


def _run(tmp_path: Path, *extra: str) -> tuple[str, dict]:
    out = tmp_path / "o"
    res = CliRunner().invoke(app, ["run", "paper-38bus", *SHORT, *extra, "--out", str(out)])
    assert res.exit_code == 0, res.output
    return " ".join(res.output.split()), json.loads((out / "summary.json").read_text())


def test_a_marginal_run_names_its_theorem(tmp_path: Path) -> None:
    text, s = _run(tmp_path)
    cal = s["risk"]["calibration"]
    assert cal["certified"] is True
    assert (cal["calibration_days"], cal["fit_days"]) == (20, 10)
    assert s["risk"]["planned_on_days"] == 10
    assert cal["promise"].startswith("split conformal risk control (Angelopoulos et al. "
                                     "2024, Theorem 1)")
    assert "split conformal risk control" in text


def test_a_cross_validated_run_says_it_is_an_estimate_with_its_stability(
        tmp_path: Path) -> None:
    text, s = _run(tmp_path, "--guarantee", "cross-validated")
    cal = s["risk"]["calibration"]
    assert cal["certified"] is None
    assert "no finite-sample guarantee" in cal["promise"]
    st = cal["stability"]
    assert len(st["fold_losses"]) == cal["folds"] == 5
    assert st["fold_loss_min"] <= st["fold_loss_max"]
    assert st["cost_gap"] >= 0
    assert st["dispatch_gap_mw"] >= 0
    assert s["risk"]["planned_on_days"] == 30
    assert "a cross-validated estimate of the plan's reliability; no finite-sample " \
           "guarantee; valid when the plan is stable across folds" in text
    assert "fold plans' held-out losses at the chosen knob range" in text


def test_a_forced_box_says_why_with_the_numbers(tmp_path: Path) -> None:
    text, s = _run(tmp_path, "--calibration-share", "0.5")
    risk = s["risk"]
    assert risk["box"] is True
    assert risk["calibration"]["certified"] is False
    assert risk["calibration"]["promise"].startswith("no guarantee")
    assert risk["calibration"]["losses"][0] is not None  # the box is scored
    for words in ("at least 19 calibration days at beta = 0.95",
                  "30 training days give 15 (risk.calibration_share = 0.5",
                  "38 training days at this share (risk.static_samples) or "
                  "risk.calibration_share >= 0.64",
                  "the box held on all 15 calibration days"):
        assert words in risk["warning"]
    assert "no candidate can be certified" in text


def test_nothing_certified_deploys_the_best_scoring_plan_evaluated() -> None:
    """Issue #34, item 0: when no candidate passes, the run does not deploy a plan that
    scored worse on the calibration days than another it evaluated (the per-row plan,
    the last candidate, is scored if the scan did not reach it); on a tie the more
    conservative one stays."""
    import numpy as np

    from wdrmpc.joint import Candidate
    from wdrmpc.joint._knob import Knob
    from wdrmpc.joint._uncertified import best_scored

    cands = tuple(Candidate(0.0 if j == 0 else 0.01 * j, 0.0) for j in range(8))
    scored = {0: (np.ones(5), 1), 3: (np.full(5, 0.4), 0), 5: (np.full(5, 0.2), 0)}

    def losses_at(j: int) -> tuple[np.ndarray, int]:
        scored[j] = (np.full(5, 0.1 if j == 7 else 0.9), 0)
        return scored[j]

    best, words = best_scored(3, scored, losses_at, 8, Knob.LEVEL, cands)
    assert best == 7
    assert 7 in scored
    assert "the per-row plan" in words
    assert "0.1000, against 0.4000" in words
    tie = {0: (np.zeros(5), 0), 7: (np.zeros(5), 0)}
    assert best_scored(0, tie, losses_at, 8, Knob.LEVEL, cands)[0] == 0


@pytest.mark.parametrize(("guarantee", "full"), [("marginal", 0), ("confident", 0),
                                                 ("cross-validated", 1)])
def test_the_split_guarantees_build_no_planner_of_all_days(monkeypatch, guarantee: str,
                                                           full: int) -> None:
    """The marginal and confident plans read their fit days only: the planner of all the
    training days (its stage 1 and row screening) is built only where it is used."""
    import numpy as np

    import wdrmpc
    from wdrmpc.joint import _planner

    built: list[int] = []
    real = _planner.JointPlanner.__init__

    def counting(self, config, network, data):  # type: ignore[no-untyped-def]
        built.append(int(np.asarray(data.pv_errors_train).shape[0]))
        real(self, config, network, data)

    monkeypatch.setattr(_planner.JointPlanner, "__init__", counting)
    r = wdrmpc.run("paper-38bus", periods=2, horizon=3, tests=50, rounds=1, ac_scenarios=0,
                   guarantee=guarantee)
    assert built.count(30) == full, built
    assert r.summary.risk.calibration is not None
