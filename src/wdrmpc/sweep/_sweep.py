"""``run_sweep``: a spec's points on :func:`run_points`, then ``results.csv`` and plots."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wdrmpc._io import prepare_output_dir
from wdrmpc.errors import SummaryError
from wdrmpc.summary import RunSummary
from wdrmpc.sweep._engine import SUMMARY, PointsReport, Runner, finished_point, run_points
from wdrmpc.sweep._results import write_outputs
from wdrmpc.sweep._spec import SweepPoint, SweepSpec, load_spec

__all__ = ["SweepResult", "run_sweep"]


@dataclass(frozen=True, eq=False)
class SweepResult:
    """The outcome of :func:`run_sweep`.

    Attributes
    ----------
    spec : the validated spec.
    points : every point of the spec, in order.
    report : what the engine did (computed, skipped, errors, summaries).
    frame : ``results.csv`` as a pandas DataFrame (one row per point).
    csv : path of ``results.csv``.
    figures : paths of the PNG figures (one per swept parameter with 2+ values).
    """

    spec: SweepSpec
    points: tuple[SweepPoint, ...]
    report: PointsReport
    frame: Any
    csv: Path
    figures: tuple[Path, ...]

    @property
    def computed(self) -> tuple[str, ...]:
        """Ids of the points computed by this call."""
        return self.report.computed

    @property
    def skipped(self) -> tuple[str, ...]:
        """Ids of the points that were already finished and not recomputed."""
        return self.report.skipped

    @property
    def errors(self) -> dict[str, dict[str, Any]]:
        """Point id -> error record for the points that failed."""
        return self.report.errors

    @property
    def complete(self) -> bool:
        """Whether every point has a summary."""
        return len(self.report.summaries) == len(self.points)


def _run_summary(point_dir: Path) -> RunSummary | None:
    """A finished point's run summary (None: not finished, or unreadable and recomputed).

    Raises :class:`~wdrmpc.errors.SummaryError` naming the file and the fix if it is not
    a run summary this version reads.
    """
    data = finished_point(point_dir)
    if data is None:
        return None
    try:
        return RunSummary.from_dict(data, str(point_dir / SUMMARY))
    except SummaryError as exc:
        raise SummaryError(f"{exc}; delete {point_dir} to compute the point again") from None


def run_sweep(
    spec: SweepSpec | str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    retries: int = 2,
    client: Any = None,
    progress: bool = False,
    on_dashboard: Callable[[str], None] | None = None,
    runner: Runner | None = None,
) -> SweepResult:
    """Run every point of a sweep (skipping finished ones) and write results and plots.

    Parameters
    ----------
    spec : a :class:`SweepSpec` or the path of a sweep TOML file.
    out : output folder: ``points/<point-id>/summary.json`` (or ``error.json``),
        ``results.csv`` and ``plots/<parameter>.png``.
    scheduler, n_workers, retries, client, progress, on_dashboard, runner :
        as in :func:`~wdrmpc.sweep.run_points`.

    Returns
    -------
    SweepResult

    Raises
    ------
    ConfigError
        The spec is invalid (names the field) or a point's scenario is rejected; raised
        before any point runs.
    SummaryError
        A finished point's ``summary.json`` is not a run summary this version reads (a
        file without ``schema_version`` is one: version 1); raised before any point runs.
    """
    sweep = load_spec(spec)
    sweep.validate_points()
    base = sweep.load_base()  # shipped to workers: a remote cluster needs no spec files
    points = tuple(sweep.points())
    tasks = [(p.point_id, base, p.overrides) for p in points]
    out_dir = prepare_output_dir(out)
    if runner is None:  # every finished point must read as a run summary, before any work
        for p in points:
            _run_summary(out_dir / "points" / p.point_id)
    report = run_points(tasks, out_dir, scheduler=scheduler, n_workers=n_workers,
                        retries=retries, client=client, runner=runner, progress=progress,
                        on_dashboard=on_dashboard, description="sweep points")
    summaries = report.summaries
    if runner is None:  # one layout in results.csv, whichever version wrote a point
        summaries = {pid: RunSummary.from_dict(s, str(out_dir / "points" / pid / SUMMARY))
                     .as_dict() for pid, s in summaries.items()}
    frame, csv, figures = write_outputs(out_dir, points, sweep.parameters, summaries,
                                        report.errors)
    return SweepResult(spec=sweep, points=points, report=report, frame=frame, csv=csv,
                       figures=tuple(figures))
