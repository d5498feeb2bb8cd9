"""Parameter sweeps on dask.distributed: resumable, retried, one summary per point.

``run_sweep(spec, out)`` runs the product of a spec's grid lists times its seeds;
``run_points(tasks, out)`` runs an arbitrary list of ``(point_id, config, overrides)``
tasks on the same machinery (used by ``wdrmpc reproduce``); ``run_fleet(spec, out)`` runs
one backtest spec over many feeders on it. Dask is imported only when a
sweep runs.
"""

from __future__ import annotations

from wdrmpc.sweep._cli import fleet_cmd, sweep_cmd
from wdrmpc.sweep._engine import (
    PointsReport,
    Task,
    connect,
    finished_point,
    run_points,
    run_summary,
)
from wdrmpc.sweep._fleet import FleetResult, FleetSpec, load_fleet, run_fleet
from wdrmpc.sweep._results import METRICS, flatten_summary, results_frame
from wdrmpc.sweep._spec import GRID_FIELDS, SweepPoint, SweepSpec, load_spec, point_id
from wdrmpc.sweep._sweep import SweepResult, run_sweep

__all__ = [
    "GRID_FIELDS",
    "METRICS",
    "FleetResult",
    "FleetSpec",
    "PointsReport",
    "SweepPoint",
    "SweepResult",
    "SweepSpec",
    "Task",
    "fleet_cmd",
    "sweep_cmd",
    "connect",
    "finished_point",
    "flatten_summary",
    "load_fleet",
    "load_spec",
    "point_id",
    "results_frame",
    "run_fleet",
    "run_points",
    "run_summary",
    "run_sweep",
]
