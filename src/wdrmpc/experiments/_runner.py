"""Run experiment specs on the sweep machinery, caching each finished point atomically.

Each point's record is written to ``OUT/points/<id>/summary.json`` by
:func:`wdrmpc.sweep.run_points` (a temporary file, then a rename) as soon as it
finishes, so a killed run keeps every point that finished and a rerun computes only the
missing ones. The id includes a hash of the point's full
parameters, so changing a spec never reuses a stale result.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc._io import json_default
from wdrmpc.errors import SummaryError
from wdrmpc.experiments._spec import Experiment, Point, resolve_config
from wdrmpc.summary import ACSection, RunSummary
from wdrmpc.sweep import finished_point

if TYPE_CHECKING:
    from wdrmpc.config import ScenarioConfig

__all__ = ["MEASURES", "ExperimentResult", "run_experiment"]

_log = logging.getLogger(__name__)

Measure = Callable[[Any, Mapping[str, Any]], dict[str, Any]]


def _summary_without_config(summary: RunSummary) -> dict[str, Any]:
    """The record's ``summary``: the run's, without the configuration (the record has the
    point's parameters)."""
    return summary.without_config().as_dict()


def measure_run(cfg: Any, params: Mapping[str, Any]) -> dict[str, Any]:
    """Closed loop plus out-of-sample reliability: the run's summary."""
    import wdrmpc

    res = wdrmpc.run(cfg, ac_scenarios=0)  # the reproduction's AC table is measure_ac
    return {"summary": _summary_without_config(res.summary)}


def measure_trajectory(cfg: Any, params: Mapping[str, Any]) -> dict[str, Any]:
    """``run`` plus the trajectories (``xarray.Dataset.to_dict``) for the figures."""
    import wdrmpc

    res = wdrmpc.run(cfg, ac_scenarios=0)  # the reproduction's AC table is measure_ac
    ds = res.trajectories
    return {"summary": _summary_without_config(res.summary),
            "trajectories": ds.to_dict(data="list")}


def measure_ac(cfg: Any, params: Mapping[str, Any]) -> dict[str, Any]:
    """``run`` plus :func:`wdrmpc.evaluation._ac.ac_validate` of its applied actions."""
    import wdrmpc
    from wdrmpc.evaluation import ac_validate

    res = wdrmpc.run(cfg, ac_scenarios=0)  # the reproduction's AC table is measure_ac
    n = int(params.get("ac_scenarios", 10000))
    ac = ac_validate(res, n_scenarios=n, rng=np.random.default_rng(cfg.seed + 1))
    return {"summary": _summary_without_config(res.summary), "ac": ac.as_dict()}


def measure_tubes(cfg: Any, params: Mapping[str, Any]) -> dict[str, Any]:
    """Stage-1 (dynamic) tube radius and static DR-CVaR radius, without stage 2.

    * dynamic radius: the largest half-width ``(a_hi - a_lo) / 2`` of the first
      station's WDR tube over the run (MWh);
    * static radius: the largest over the run's hours of
      ``(kappa_plus(t) + kappa_minus(t)) / 2`` (MW), the half-width of the DR-CVaR
      interval of the total PV forecast error ``1^T xi_t``, i.e. the generator
      margin a participation factor of 1 would need.
    """
    from wdrmpc.data import from_config
    from wdrmpc.dro import kappa
    from wdrmpc.mpc import run_stage1

    rng = np.random.default_rng(cfg.seed)
    data = from_config(cfg, rng)
    t0 = time.perf_counter()
    stage1 = run_stage1(cfg, data)
    stage1_s = time.perf_counter() - t0
    radius = np.asarray(stage1.radius)
    tl = cfg.time.periods
    lo, hi = data.pv_error_support
    xs = np.asarray(data.pv_errors_train)
    half = []
    for t in range(tl):
        kp, km = kappa(xs[:, t, :], cfg.risk.beta, cfg.risk.radius, (lo[t], hi[t]),
                       method=cfg.solver.dr_reformulation)
        half.append(0.5 * (kp + km))
    return {
        "dynamic_radius_mwh": float(radius[: tl + 1, 0].max()),
        "dynamic_radius_by_station_mwh": radius[: tl + 1].max(axis=0).tolist(),
        "static_radius_mw": float(max(half)),
        "static_radius_by_hour_mw": [float(h) for h in half],
        "stage1_s": stage1_s,
    }


#: Measures by name (add your own: a function ``(config, params) -> dict``).
MEASURES: dict[str, Measure] = {
    "run": measure_run,
    "trajectory": measure_trajectory,
    "ac": measure_ac,
    "tubes": measure_tubes,
}


def check_record(point_dir: Path) -> None:
    """Check a cached point's record: its run summary and AC check (if it has them) read
    with this version's :class:`~wdrmpc.summary.RunSummary` (a summary without
    ``schema_version`` is version 1). An unreadable file is recomputed; one of another
    layout raises :class:`~wdrmpc.errors.SummaryError` naming the file and the fix."""
    record = finished_point(point_dir)
    result = record.get("result") if record is not None else None
    if not isinstance(result, Mapping):
        return
    where = f"{point_dir / 'summary.json'} (result"
    try:
        if "summary" in result:
            RunSummary.from_dict(result["summary"], f"{where}.summary)")
        if "ac" in result:
            ACSection.from_dict(result["ac"], f"{where}.ac)")
    except SummaryError as exc:
        raise SummaryError(f"{exc}; delete {point_dir} to compute the point again") from None


class ExperimentResult:
    """The points of one experiment with their results (cached or fresh).

    Attributes
    ----------
    experiment : Experiment
    points : list of Point
    results : dict
        Point id -> the stored record (``params``, ``swept``, ``result``, ``elapsed_s``).
    computed : list of str
        Ids computed in this call (the rest came from the cache).
    """

    def __init__(self, experiment: Experiment, points: list[Point],
                 results: dict[str, dict[str, Any]], computed: list[str]) -> None:
        self.experiment = experiment
        self.points = points
        self.results = results
        self.computed = computed

    def records(self) -> list[dict[str, Any]]:
        """The stored records in sweep order."""
        return [self.results[p.id] for p in self.points]


def _measure_point(name: str, config_name: str, measure: str, cfg: ScenarioConfig,
                   params: dict[str, Any]) -> dict[str, Any]:
    """Worker-side body of one experiment point: the measure plus its record."""
    t0 = time.perf_counter()
    result = MEASURES[measure](cfg, params)
    record = {
        "experiment": name,
        "config": config_name,
        "measure": measure,
        "params": dict(params),
        "result": result,
        "elapsed_s": time.perf_counter() - t0,
    }
    clean: dict[str, Any] = json.loads(json.dumps(record, default=json_default))
    return clean


def run_experiment(
    experiment: Experiment,
    out: str | os.PathLike[str],
    *,
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
    client: Any = None,
    scheduler: str | None = None,
    n_workers: int = 1,
) -> ExperimentResult:
    """Run (or resume) every point of ``experiment`` on the sweep machinery.

    The points go through :func:`wdrmpc.sweep.run_points` (dask.distributed): each
    finished point is written atomically to ``out/points/<id>/summary.json`` as it
    completes, a failing point is retried and then recorded in ``error.json``, and a
    rerun computes only the missing points.

    Parameters
    ----------
    experiment : Experiment
    out : path
        Output folder.
    quick : bool, optional
        Use the spec's quick overrides and sweep.
    progress : callable, optional
        Called with a one-line message per experiment.
    client : distributed.Client, optional
        An existing client (one cluster for many experiments); else one is started.
    scheduler : str, optional
        Address of an existing scheduler (ignored with ``client``).
    n_workers : int, optional
        Size of a local cluster started here. The default 1 keeps timing measurements
        free of competing points.

    Returns
    -------
    ExperimentResult

    Raises
    ------
    KeyError
        The spec names an unknown measure.
    RuntimeError
        A point still failed after its retries (finished points are kept).
    """
    from wdrmpc.sweep import run_points

    if experiment.measure not in MEASURES:
        raise KeyError(
            f"experiment {experiment.name!r}: unknown measure {experiment.measure!r}; "
            f"known: {sorted(MEASURES)}"
        )
    points = experiment.points(quick)
    for p in points:  # a cached record must read with this version, before any work
        check_record(Path(out) / "points" / p.id)
    tasks = [(p.id, resolve_config(experiment.config, p.params), dict(p.params))
             for p in points]
    body = functools.partial(_measure_point, experiment.name, experiment.config,
                             experiment.measure)
    report = run_points(tasks, out, runner=body, client=client, scheduler=scheduler,
                        n_workers=n_workers, description=experiment.name)
    if report.errors:
        first = next(iter(report.errors.values()))
        raise RuntimeError(
            f"experiment {experiment.name!r}: {len(report.errors)} point(s) failed after "
            f"retries (first: {first.get('message')}); finished points are kept in "
            f"{Path(out) / 'points'} and a rerun computes only the missing ones"
        )
    results = {}
    for p in points:
        record = dict(report.summaries[p.id])
        record["id"] = p.id
        record["swept"] = json.loads(json.dumps(dict(p.swept), default=json_default))
        results[p.id] = record
    if progress is not None:
        progress(f"{experiment.name}: {len(report.computed)} computed, "
                 f"{len(report.skipped)} from cache")
    return ExperimentResult(experiment, points, results, list(report.computed))
