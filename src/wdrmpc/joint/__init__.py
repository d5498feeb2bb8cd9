"""The joint target: ``beta`` is the probability that the whole closed-loop run holds.

A stage after the evaluation: it plans closed loops (:class:`JointPlanner`, one
persistent LP at any per-row levels and radius), scores them on held-out training days
with the evaluation's violation check, and chooses the plan. Two ways to choose:

* conformal calibration of one knob on the closed loop's own outcome
  (:func:`calibrate_knob`; ``risk.allocation = "conformal"``, the default), with a
  marginal or a confident guarantee (``risk.guarantee``);
* the union bound over the run's rows (:meth:`JointPlanner.allocate`, iterative risk
  allocation or uniform Bonferroni) with the radius from :func:`calibrate_radius`.

:func:`plan_joint` is the driver the runner calls. See docs/reliability.md.
"""

from __future__ import annotations

from wdrmpc.joint._conformal import (
    GUARANTEES,
    Candidate,
    Knob,
    KnobCalibration,
    KnobCalibrationSummary,
    calibrate_knob,
    crc_allowed_loss,
    first_feasible,
    fold_data,
    hb_p_value,
    knob_candidates,
    min_confident_days,
    min_marginal_days,
    per_row_allocation,
    scan,
)
from wdrmpc.joint._planner import AllocationStep, JointPlan, JointPlanner
from wdrmpc.joint._rolling import THETA_BOX, RollingRiskControl, knob_at, theta_of
from wdrmpc.joint._target import JointRun, check_knob, fixed_radius, plan_joint
from wdrmpc.joint._union import (
    RadiusCalibration,
    RadiusCalibrationSummary,
    calibrate_radius,
    radius_floor,
)

__all__ = [
    "GUARANTEES",
    "THETA_BOX",
    "AllocationStep",
    "Candidate",
    "JointPlan",
    "JointPlanner",
    "JointRun",
    "Knob",
    "KnobCalibration",
    "KnobCalibrationSummary",
    "RadiusCalibration",
    "RadiusCalibrationSummary",
    "RollingRiskControl",
    "calibrate_knob",
    "calibrate_radius",
    "check_knob",
    "crc_allowed_loss",
    "first_feasible",
    "fixed_radius",
    "fold_data",
    "hb_p_value",
    "knob_at",
    "knob_candidates",
    "min_confident_days",
    "min_marginal_days",
    "per_row_allocation",
    "plan_joint",
    "radius_floor",
    "scan",
    "theta_of",
]
