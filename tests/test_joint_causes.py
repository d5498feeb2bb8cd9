"""Why a calibration certified nothing (issue #34, item 0): the calibration-day failures of
the deployed and of the most conservative feasible candidate, by family, and the dominant
cause named in words in the warning and in ``risk.calibration.causes``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wdrmpc.joint._causes import (
    PAIRS,
    add_no_plan,
    failure_causes,
    family_words,
    tally_failures,
)


def test_the_dominant_cause_is_the_conservative_plans_worst_family() -> None:
    tallies = {3: {PAIRS: 100, "joint": 40, "curtailment": 35, "voltage": 10, "soc": 0},
               7: {PAIRS: 100, "joint": 20, "curtailment": 5, "voltage": 18, "soc": 0}}
    names = {3: "radius 0.01", 7: "radius 0.001"}
    c = failure_causes(7, 3, tallies, names, 0.0)
    assert c is not None
    assert c.dominant == "curtailment"  # the conservative plan's, not the deployed one's
    assert c.conservative is not None
    assert c.deployed is not None
    assert c.conservative.shares["curtailment"] == pytest.approx(0.35)
    assert list(c.conservative.shares)[:2] == ["curtailment", "voltage"]  # largest first
    assert c.deployed.joint == pytest.approx(0.2)
    assert "a curtailment the linear rule cannot express" in c.cause
    assert "35.0% of the calibration pairs of the most conservative feasible plan" in c.cause
    assert "radius 0.001, 20.0% of 100 pairs failing: voltage 18.0%, curtailment 5.0%" \
        in c.cause


def test_a_conservative_plan_that_holds_points_at_the_deployed_plan() -> None:
    tallies = {0: {PAIRS: 50, "joint": 0, "voltage": 0},
               4: {PAIRS: 50, "joint": 5, "voltage": 5}}
    c = failure_causes(4, 0, tallies, {0: "the box", 4: "level 0.05"}, 0.0)
    assert c is not None
    assert c.dominant == "voltage"
    assert "the voltage limits: it fails on 10.0% of the calibration pairs of the deployed " \
           "plan" in c.cause
    assert "the box, no failing pair of 50" in c.cause


def test_no_failure_and_no_pairs() -> None:
    held = failure_causes(0, 0, {0: {PAIRS: 30, "joint": 0, "soc": 0}}, {0: "the box"}, 0.0)
    assert held is not None
    assert held.dominant is None
    assert held.cause.startswith("no limit failed on the calibration days")
    # a candidate with no pair counted (not scored, or soft) gives no breakdown
    assert failure_causes(0, 0, {0: {}}, {0: "the box"}, 0.0) is None
    assert failure_causes(None, None, {}, {}, 0.0) is None


def test_the_words_of_each_cause() -> None:
    assert family_words("soc", 0.02).startswith("the tube floor (the SoC tube sits at level "
                                                "0.02")
    assert family_words("soc", 0.0) == "the SoC limits"
    assert family_words("thermal", 0.0) == "the branch thermal limits"
    assert "does not fit its battery" in family_words("tube", 0.0)
    tally: dict[str, int] = {}
    add_no_plan(tally, 12)
    assert tally == {"tube": 12, "joint": 12, PAIRS: 12}


def test_the_tally_agrees_with_the_joint_check() -> None:
    """The per-family tally and the joint failures it returns are the evaluation's."""
    import wdrmpc
    from wdrmpc.evaluation import fast_violations, joint_failures
    from wdrmpc.families import TOL

    r = wdrmpc.run("paper-38bus", periods=2, horizon=3, tests=20, rounds=1, ac_scenarios=0,
                   target="individual", epsilon=0.001)
    loop, data = r.loop, r.data
    rng = np.random.default_rng(3)
    w = data.disturbance_model.sample(rng, 40)
    days = np.asarray(data.pv_errors_train)[:4] * 4.0  # scaled up: some pairs fail
    day_of = np.repeat(np.arange(4), 10)
    tally: dict[str, int] = {}
    bad = tally_failures(loop, w, days, day_of, tally)
    np.testing.assert_array_equal(bad, joint_failures(loop, w, days, day_of=day_of))
    viol = fast_violations(loop, w, days, day_of=day_of)
    assert tally[PAIRS] == 40
    assert tally["joint"] == int(bad.sum())
    for k, v in tally.items():
        if k not in (PAIRS, "joint"):
            assert v == int((viol[k] > TOL).sum())
    assert tally["joint"] > 0


def test_a_run_that_certifies_nothing_names_its_dominant_cause(monkeypatch,
                                                               tmp_path: Path) -> None:
    """Voltage failures planted on every other calibration pair: nothing is certified, the
    warning and the summary name the voltage limits, with the share counted."""
    from typer.testing import CliRunner

    from wdrmpc.cli import app
    from wdrmpc.joint import _causes
    from wdrmpc.summary import read_summary

    real = _causes.fast_violations

    def planted(loop, w, xi, **kw):  # type: ignore[no-untyped-def]
        out = real(loop, w, xi, **kw)
        out["voltage"] = np.where(np.arange(np.asarray(w).shape[0]) % 2 == 0, 1.0,
                                  out["voltage"])
        return out

    monkeypatch.setattr(_causes, "fast_violations", planted)
    out = tmp_path / "o"
    res = CliRunner().invoke(app, ["run", "paper-38bus", "--periods", "2", "--horizon", "3",
                                   "--tests", "50", "--rounds", "1", "--no-ac", "--no-check",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    cal = s["risk"]["calibration"]
    assert cal["certified"] is False
    causes = cal["causes"]
    assert causes["dominant"] == "voltage"
    for side in ("deployed", "conservative"):
        assert causes[side]["shares"]["voltage"] >= 0.5
    assert "the dominant cause is the voltage limits" in s["risk"]["warning"].lower()
    assert "the dominant cause is the voltage limits" in " ".join(res.output.split()).lower()
    back = read_summary(out / "summary.json")
    assert back.risk.calibration is not None
    assert back.risk.calibration["causes"].dominant == "voltage"
