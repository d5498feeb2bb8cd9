"""Out-of-sample reliability of closed-loop runs and its batch AC power-flow validation."""

from wdrmpc.evaluation._ac import ACValidation, ac_validate, reactive_injections
from wdrmpc.evaluation._reliability import (
    DIAGNOSTICS,
    FAMILIES,
    Realisations,
    Reliability,
    clean_pairs,
    evaluate,
    families,
    fast_violations,
    in_sample_joint,
    joint_failures,
    joint_families,
    realise,
    violations,
)

__all__ = [
    "DIAGNOSTICS",
    "FAMILIES",
    "ACValidation",
    "Realisations",
    "Reliability",
    "ac_validate",
    "clean_pairs",
    "evaluate",
    "families",
    "fast_violations",
    "in_sample_joint",
    "joint_failures",
    "joint_families",
    "reactive_injections",
    "realise",
    "violations",
]
