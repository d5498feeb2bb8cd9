"""Out-of-sample reliability of closed-loop runs and its batch AC power-flow validation."""

from wdrmpc.evaluation._ac import ACValidation, ac_validate, reactive_injections
from wdrmpc.evaluation._calibration import (
    RadiusCalibration,
    calibrate_radius,
    in_sample_joint,
    radius_floor,
)
from wdrmpc.evaluation._reliability import (
    DIAGNOSTICS,
    FAMILIES,
    Realisations,
    Reliability,
    evaluate,
    fast_violations,
    joint_families,
    realise,
    violations,
)

__all__ = [
    "DIAGNOSTICS",
    "FAMILIES",
    "ACValidation",
    "RadiusCalibration",
    "Realisations",
    "Reliability",
    "ac_validate",
    "calibrate_radius",
    "evaluate",
    "fast_violations",
    "in_sample_joint",
    "joint_families",
    "radius_floor",
    "reactive_injections",
    "realise",
    "violations",
]
