"""What went wrong in a run's soft-fallback periods: a short report and the full list.

A period whose hard problem is infeasible is solved with penalised slacks (see
:meth:`~wdrmpc.mpc.Stage2Model.solve`); each element that needed slack is a
:class:`~wdrmpc.mpc.Violation`. On a grid that cannot be operated this is hundreds of
lines, so the console gets :func:`soft_report_lines` (counts per family and the worst
element with bus, clock time and units: a screen at most) and the output folder gets
every violation as ``violations.csv`` (:func:`write_violations_csv`).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wdrmpc._io import KeyedRecord
from wdrmpc.mpc import PeriodStatus

if TYPE_CHECKING:
    from wdrmpc.simulation._loop import ClosedLoop

__all__ = ["SoftLimit", "SoftReport", "SoftWorst", "clock_time", "soft_report",
           "soft_report_lines", "write_violations_csv"]

_FIELDS = ("t0", "family", "side", "element", "bus", "step", "slot", "clock", "amount",
           "unit", "description")


def clock_time(slot: int, start_hour: float, dt_h: float) -> str:
    """Clock time ``HH:MM`` at which ``slot`` starts, with ``(+N d)`` past the first day."""
    minutes = round((start_hour + slot * dt_h) * 60)
    day, rest = divmod(minutes, 24 * 60)
    text = f"{rest // 60:02d}:{rest % 60:02d}"
    return f"{text} (+{day} d)" if day else text


def _rows(loop: Any) -> list[dict[str, Any]]:
    time_cfg = loop.config.time
    rows = []
    for p in loop.periods:
        if p.status is not PeriodStatus.SOFT:
            continue
        for v in p.violation_details:
            rows.append({
                "t0": p.t0, "family": v.family, "side": str(v.side), "limit": v.limit,
                "element": v.element, "bus": v.bus,
                "step": v.step, "slot": v.slot,
                "clock": clock_time(v.slot, time_cfg.start_hour, time_cfg.dt_h),
                "amount": v.amount, "unit": v.unit, "description": str(v),
            })
    return rows


@dataclass(frozen=True)
class SoftWorst(KeyedRecord):
    """The element of one side of a family's limits that needed the most slack."""

    t0: int
    element: str
    bus: int | str
    step: int
    slot: int
    clock: str
    amount: float
    unit: str


@dataclass(frozen=True)
class SoftLimit(KeyedRecord):
    """One side of a family's limits (``"voltage lower"``) over the soft periods: the
    elements that needed slack, those at applied steps, and the worst."""

    count: int
    applied: int
    worst: SoftWorst


@dataclass(frozen=True)
class SoftReport(KeyedRecord):
    """The soft-fallback periods, and per side of a family's limits what needed slack
    (``summary.json``'s ``periods.soft_summary``)."""

    periods: tuple[int, ...]
    count: int
    families: Mapping[str, SoftLimit]


def soft_report(loop: Any) -> SoftReport:
    """Soft-fallback periods, and per side of a family's limits the count and the worst
    element."""
    soft = tuple(p.t0 for p in loop.periods if p.status is PeriodStatus.SOFT)
    rows: dict[str, list[dict[str, Any]]] = {}
    for row in _rows(loop):
        rows.setdefault(row["limit"], []).append(row)
    limits = {}
    for limit, group in rows.items():
        w = max(group, key=lambda r: r["amount"])  # the first of equal amounts
        limits[limit] = SoftLimit(
            count=len(group), applied=sum(r["step"] == 0 for r in group),
            worst=SoftWorst(**{k: w[k] for k in ("t0", "element", "bus", "step", "slot",
                                                 "clock", "amount", "unit")}))
    return SoftReport(periods=soft, count=len(soft), families=limits)


def write_violations_csv(loop: ClosedLoop, path: str | os.PathLike[str]) -> Path:
    """Every violation of every soft-fallback period, one row each (CSV)."""
    target = Path(path)
    with target.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(_rows(loop))
    return target


def soft_report_lines(report: SoftReport, n_periods: int, where: str | None) -> list[str]:
    """The console summary of :func:`soft_report`: one line per family (at most ~10 lines)."""
    if not report.count:
        return []
    periods = ", ".join(str(t) for t in report.periods[:12])
    more = ", ..." if report.count > 12 else ""
    lines = [
        f"{report.count} of {n_periods} periods were infeasible and fell back to the soft "
        f"problem (periods {periods}{more}); their plans needed slack on these limits "
        "(step 0 of each plan is applied):",
    ]
    for family, info in sorted(report.families.items()):
        w = info.worst
        lines.append(
            f"  {family}: {info.count} violations ({info.applied} at applied steps), "
            f"worst {w.amount:.3g} {w.unit} at "
            f"{w.element} {w.bus}, {w.clock} (slot {w.slot}, period {w.t0})"
        )
    if where is not None:
        lines.append(f"every violation: {where}")
    lines.append("`wdrmpc check CONFIG` says what blocks the problem and what would fix it.")
    return lines
