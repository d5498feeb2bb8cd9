"""Why a calibration certified nothing: the calibration-day failures by constraint family.

While the knob calibration scores a candidate it counts, per family the run counts in
``joint`` (:func:`wdrmpc.families.counted_names`), the (calibration day, held-out
sequence) pairs on which the candidate's plan violates that family's limits (the
evaluation's :func:`~wdrmpc.evaluation.fast_violations`, the same check that gives the
loss). When no candidate is certified, :func:`failure_causes` reads those tallies for the
deployed (best-scoring) candidate and for the most conservative feasible one, and names
the family that fails on most pairs of the latter (the plan the knob cannot make safer)
in words: a curtailment the linear rule cannot express, the tube floor, or a limit.
These shares are counts on the calibration days, not a promise.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc._io import KeyedRecord
from wdrmpc.evaluation import fast_violations
from wdrmpc.families import TOL, by_name, counted_names

if TYPE_CHECKING:
    from wdrmpc.simulation import ClosedLoop

__all__ = ["FailureCauses", "FamilyFailures", "failure_causes", "family_words", "tally_failures"]

#: the pseudo-family of pairs whose fold had no plan (its SoC tube did not fit its battery)
NO_TUBE = "tube"
#: the key of a tally that counts its pairs
PAIRS = "pairs"


@dataclass(frozen=True, kw_only=True)
class FamilyFailures(KeyedRecord):
    """One candidate's failures on the calibration days (docs/summary-schema.md,
    ``risk.calibration.causes``): ``plan`` names it, ``pairs`` the (day, sequence) pairs
    it was scored on, ``joint`` the share of them failing any counted limit, ``shares``
    the share failing each family's limits (every family the run counts, ``"tube"`` for
    pairs of a fold whose SoC tube did not fit), largest first."""

    candidate: int
    plan: str
    pairs: int
    joint: float
    shares: Mapping[str, float]


@dataclass(frozen=True, kw_only=True)
class FailureCauses(KeyedRecord):
    """Why the calibration certified nothing (``risk.calibration.causes``): the failures
    of the deployed candidate and of the most conservative feasible one (null where no
    candidate was planned without the soft problem), the ``dominant`` family (the one
    failing on most pairs of the most conservative feasible plan; null when nothing
    failed there) and ``cause``, the words the run printed."""

    deployed: FamilyFailures | None
    conservative: FamilyFailures | None
    dominant: str | None
    cause: str


def tally_failures(loop: ClosedLoop, w: np.ndarray, xi_days: np.ndarray, day_of: np.ndarray,
                   tally: dict[str, int] | None) -> np.ndarray:
    """``(n,)`` whether each (day, sequence) pair violates a limit counted in ``joint``
    (what :func:`~wdrmpc.evaluation.joint_failures` returns), adding to ``tally`` (if
    given) the pairs failing each counted family and, under ``"pairs"``, the pairs."""
    viol = fast_violations(loop, w, xi_days, day_of=day_of)
    bad = np.zeros(np.asarray(w).shape[0], dtype=bool)
    for k in counted_names(loop.spec):
        fails = viol[k] > TOL
        bad |= fails
        if tally is not None:
            tally[k] = tally.get(k, 0) + int(fails.sum())
    if tally is not None:
        tally[PAIRS] = tally.get(PAIRS, 0) + int(bad.size)
        tally["joint"] = tally.get("joint", 0) + int(bad.sum())
    return bad


def add_no_plan(tally: dict[str, int] | None, pairs: int) -> None:
    """Count ``pairs`` pairs of a fold with no plan (its tube did not fit): all fail."""
    if tally is None:
        return
    for k in (NO_TUBE, "joint", PAIRS):
        tally[k] = tally.get(k, 0) + int(pairs)


def family_words(name: str, tube_level: float) -> str:
    """The cause a failing family stands for, in words (``tube_level``: the level the
    box's SoC tube sits at, 0 when it spans the disturbance's whole support)."""
    if name == NO_TUBE:
        return "the SoC tube, which does not fit its battery (no plan)"
    if name == "curtailment":
        return ("a curtailment the linear rule cannot express (the participation rule "
                "moves a PV unit's curtailment below 0 or beyond what the unit produces: "
                "the PV curtailment limits)")
    if name == "soc" and tube_level > 0:
        return (f"the tube floor (the SoC tube sits at level {tube_level:.3g}, not the EV "
                "disturbance's whole support: SoC limits)")
    return f"the {by_name(name).label}"


def _failures(j: int, plan: str, tally: Mapping[str, int]) -> FamilyFailures:
    pairs = max(int(tally.get(PAIRS, 0)), 1)
    shares = {k: v / pairs for k, v in tally.items() if k not in (PAIRS, "joint")}
    ordered = dict(sorted(shares.items(), key=lambda kv: (-kv[1], kv[0])))
    return FamilyFailures(candidate=j, plan=plan, pairs=int(tally.get(PAIRS, 0)),
                          joint=tally.get("joint", 0) / pairs, shares=ordered)


def _listing(f: FamilyFailures) -> str:
    failing = [f"{k} {v:.1%}" for k, v in f.shares.items() if v > 0]
    if not failing:
        return f"{f.plan}, no failing pair of {f.pairs}"
    return f"{f.plan}, {f.joint:.1%} of {f.pairs} pairs failing: {', '.join(failing)}"


def failure_causes(deployed: int | None, conservative: int | None,
                   tallies: Mapping[int, Mapping[str, int]], name: dict[int, str],
                   tube_level: float) -> FailureCauses | None:
    """The breakdown of a calibration that certified nothing (None: neither candidate
    was scored without the soft problem)."""
    def record(j: int | None) -> FamilyFailures | None:
        if j is None or not tallies.get(j, {}).get(PAIRS):
            return None  # not scored without the soft problem, or no pair counted
        return _failures(j, name[j], tallies[j])

    dep, con = record(deployed), record(conservative)
    if dep is None and con is None:
        return None
    ref = con if con is not None and con.joint > 0 else dep
    assert ref is not None
    top = next(((k, v) for k, v in ref.shares.items() if v > 0), None)
    parts = [_listing(dep)] if dep is not None else []
    if con is not None and (dep is None or con.candidate != dep.candidate):
        parts.append(_listing(con))
    listing = "; ".join(parts)
    if top is None:
        cause = f"no limit failed on the calibration days ({listing})"
        return FailureCauses(deployed=dep, conservative=con, dominant=None, cause=cause)
    which = "the most conservative feasible plan" if ref is con else "the deployed plan"
    cause = (f"the dominant cause is {family_words(top[0], tube_level)}: it fails on "
             f"{top[1]:.1%} of the calibration pairs of {which} (by family: {listing})")
    return FailureCauses(deployed=dep, conservative=con, dominant=top[0], cause=cause)
