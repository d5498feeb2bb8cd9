"""Out-of-sample reliability of closed-loop runs and its batch AC power-flow validation.

The families measured and counted in ``joint`` are :mod:`wdrmpc.families`'.
"""

from wdrmpc.evaluation._ac import ACValidation, ac_validate, reactive_injections
from wdrmpc.evaluation._day import DayOutcome, realised_day
from wdrmpc.evaluation._fast import fast_violations
from wdrmpc.evaluation._reliability import (
    FEW_TEST_DAYS,
    ElementShare,
    FewTestDaysWarning,
    Realisations,
    Reliability,
    clean_pairs,
    evaluate,
    in_sample_joint,
    joint_failures,
    realise,
    violations,
    wilson,
)

__all__ = [
    "FEW_TEST_DAYS",
    "ACValidation",
    "DayOutcome",
    "ElementShare",
    "FewTestDaysWarning",
    "Realisations",
    "Reliability",
    "ac_validate",
    "clean_pairs",
    "evaluate",
    "fast_violations",
    "in_sample_joint",
    "joint_failures",
    "reactive_injections",
    "realise",
    "realised_day",
    "violations",
    "wilson",
]
