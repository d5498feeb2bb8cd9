"""The closed loop (Algorithm 1): stage 1 once, then the receding-horizon stage-2 solves."""

from wdrmpc.simulation._loop import (
    ClosedLoop,
    assemble,
    closed_loop,
    run_periods,
    soft_periods,
)
from wdrmpc.simulation._report import (
    SoftLimit,
    SoftReport,
    SoftWorst,
    clock_time,
    soft_report,
    soft_report_lines,
    write_violations_csv,
)

__all__ = [
    "ClosedLoop",
    "SoftLimit",
    "SoftReport",
    "SoftWorst",
    "assemble",
    "clock_time",
    "closed_loop",
    "run_periods",
    "soft_periods",
    "soft_report",
    "soft_report_lines",
    "write_violations_csv",
]
