"""The closed loop (Algorithm 1): stage 1 once, then the receding-horizon stage-2 solves."""

from wdrmpc.simulation._joint import AllocationStep, JointPlan, JointPlanner
from wdrmpc.simulation._loop import (
    TUBE_METHOD,
    ClosedLoop,
    Prepared,
    build_dr,
    build_spec,
    closed_loop,
    degradation_cost_per_mwh,
    feedback_margins,
    run_stage1,
    soft_periods,
)

__all__ = [
    "TUBE_METHOD",
    "AllocationStep",
    "ClosedLoop",
    "JointPlan",
    "JointPlanner",
    "Prepared",
    "build_dr",
    "build_spec",
    "closed_loop",
    "degradation_cost_per_mwh",
    "feedback_margins",
    "run_stage1",
    "soft_periods",
]
