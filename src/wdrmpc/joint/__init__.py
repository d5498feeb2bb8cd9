"""The joint target: ``beta`` is the probability that the whole closed-loop run holds.

A stage after the evaluation: it plans closed loops (:class:`JointPlanner`, one
persistent LP at any per-row levels and radius), scores them on held-out training days
with the evaluation's violation check, and chooses the plan. Two ways to choose:

* conformal calibration of one knob on the closed loop's own outcome
  (:func:`calibrate_knob`; ``risk.allocation = "conformal"``, the default), with
  ``risk.guarantee``: ``"marginal"`` (split conformal risk control, a theorem for the
  deployed fit plan), ``"confident"`` (Learn then Test on the same split, a theorem) or
  ``"cross-validated"`` (a K-fold estimate for the plan refitted on all days: no
  finite-sample guarantee);
* the union bound over the run's rows (:meth:`JointPlanner.allocate`, iterative risk
  allocation or uniform Bonferroni) with the radius from :func:`calibrate_radius`.

:func:`plan_joint` is the driver the runner calls. See docs/reliability.md.
"""

from __future__ import annotations

from wdrmpc.joint._causes import FailureCauses, FamilyFailures
from wdrmpc.joint._conformal import (
    GUARANTEES,
    calibrate_knob,
    fold_data,
    knob_candidates,
    per_row_allocation,
    split_days,
)
from wdrmpc.joint._knob import (
    CROSS_VALIDATED_WORDS,
    Candidate,
    FoldStability,
    Knob,
    KnobCalibration,
    KnobCalibrationSummary,
    fold_stability,
)
from wdrmpc.joint._planner import AllocationStep, JointPlan, JointPlanner, PlannerInputs
from wdrmpc.joint._rolling import THETA_BOX, RollingRiskControl, knob_at, theta_of
from wdrmpc.joint._statistics import (
    ScanResult,
    crc_allowed_loss,
    first_feasible,
    hb_p_value,
    min_confident_days,
    min_marginal_days,
    scan,
)
from wdrmpc.joint._target import JointRun, check_knob, fixed_radius, plan_joint
from wdrmpc.joint._union import (
    RadiusCalibration,
    RadiusCalibrationSummary,
    calibrate_radius,
    radius_floor,
)

__all__ = [
    "CROSS_VALIDATED_WORDS",
    "GUARANTEES",
    "THETA_BOX",
    "AllocationStep",
    "Candidate",
    "FailureCauses",
    "FamilyFailures",
    "FoldStability",
    "JointPlan",
    "JointPlanner",
    "JointRun",
    "Knob",
    "KnobCalibration",
    "KnobCalibrationSummary",
    "PlannerInputs",
    "RadiusCalibration",
    "RadiusCalibrationSummary",
    "RollingRiskControl",
    "ScanResult",
    "calibrate_knob",
    "calibrate_radius",
    "check_knob",
    "crc_allowed_loss",
    "first_feasible",
    "fixed_radius",
    "fold_data",
    "fold_stability",
    "hb_p_value",
    "knob_at",
    "knob_candidates",
    "min_confident_days",
    "min_marginal_days",
    "per_row_allocation",
    "plan_joint",
    "radius_floor",
    "scan",
    "split_days",
    "theta_of",
]
