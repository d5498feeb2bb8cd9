"""The closed loop (Algorithm 1): stage 1 once, then the receding-horizon stage-2 solves."""

from wdrmpc.simulation._loop import (
    TUBE_METHOD,
    ClosedLoop,
    Prepared,
    assemble,
    build_dr,
    build_spec,
    closed_loop,
    curtailable_pv,
    degradation_cost_per_mwh,
    feedback_margins,
    prepare,
    run_periods,
    run_stage1,
    select_voltage_rows,
    soft_periods,
)
from wdrmpc.simulation._report import (
    clock_time,
    soft_report,
    soft_report_lines,
    write_violations_csv,
)

__all__ = [
    "TUBE_METHOD",
    "ClosedLoop",
    "Prepared",
    "assemble",
    "build_dr",
    "build_spec",
    "clock_time",
    "closed_loop",
    "curtailable_pv",
    "degradation_cost_per_mwh",
    "feedback_margins",
    "prepare",
    "run_periods",
    "run_stage1",
    "select_voltage_rows",
    "soft_periods",
    "soft_report",
    "soft_report_lines",
    "write_violations_csv",
]
