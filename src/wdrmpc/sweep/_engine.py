"""Run a list of points on dask.distributed, resumably: skip finished, retry, record errors.

Each task is ``(point_id, config, overrides)``; a worker computes
``runner(config, overrides)`` (by default the summary of :func:`wdrmpc.run`), the result
streams back to the client, which writes ``<out>/points/<point_id>/summary.json``
atomically as each point finishes. A point whose ``summary.json`` exists is never
recomputed; a point that still fails after ``retries`` retries (exceptions or dead
workers) is written as ``error.json`` and recomputed by the next run.
"""

from __future__ import annotations

import json
import logging
import os
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wdrmpc._io import write_json_atomic
from wdrmpc.errors import ConfigError
from wdrmpc.sweep._spec import check_point_id

__all__ = ["PointsReport", "Task", "connect", "finished_point", "run_points", "run_summary"]

logger = logging.getLogger(__name__)

#: ``(point_id, config, overrides)``: config is a built-in name, a TOML path or a
#: :class:`~wdrmpc.config.ScenarioConfig`; overrides are :func:`wdrmpc.run` keywords.
Task = tuple[str, Any, dict[str, Any]]
Runner = Callable[[Any, dict[str, Any]], dict[str, Any]]

SUMMARY = "summary.json"
ERROR = "error.json"


def run_summary(config: Any, overrides: dict[str, Any]) -> dict[str, Any]:
    """Default task body: ``wdrmpc.run(config, **overrides).summary.as_dict()``, the
    content of the run's ``summary.json`` (runs on a worker)."""
    from wdrmpc.runner import run

    return run(config, **overrides).summary.as_dict()


def _show_warning(message: Warning | str, category: type[Warning], filename: str,
                  lineno: int, file: Any = None, line: str | None = None) -> None:
    """A worker's warning as ``warning: <message>`` on its stderr, as the command line
    prints them (not Python's source line)."""
    import sys

    print(f"warning: {message}", file=sys.stderr, flush=True)


def _execute(runner: Runner, config: Any, overrides: dict[str, Any]) -> dict[str, Any]:
    """Worker-side wrapper: run one point and time it."""
    import warnings

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        summary = runner(config, dict(overrides))
    if not isinstance(summary, dict):
        raise TypeError(f"a point runner must return a dict, got {type(summary).__name__}")
    return {"summary": summary, "wall_s": time.perf_counter() - t0}


def finished_point(point_dir: Path) -> dict[str, Any] | None:
    """The point's finished summary, or ``None`` if it is missing or unreadable."""
    path = point_dir / SUMMARY
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        logger.warning("ignoring unreadable %s; the point will be recomputed", path)
        return None
    return data if isinstance(data, dict) else None


@dataclass(frozen=True)
class PointsReport:
    """What :func:`run_points` did.

    Attributes
    ----------
    out : the output folder; each point lives in ``out/points/<point_id>/``.
    summaries : point id -> summary, for every finished point (old and new).
    errors : point id -> error record (type, message, traceback), for failed points.
    computed : ids computed by this call (successfully).
    skipped : ids already finished before this call (not recomputed).
    dashboard : the Dask dashboard address used, if any.
    wall_s : wall-clock seconds of the call.
    """

    out: Path
    summaries: dict[str, dict[str, Any]]
    errors: dict[str, dict[str, Any]]
    computed: tuple[str, ...]
    skipped: tuple[str, ...]
    dashboard: str | None = None
    wall_s: float = 0.0
    order: tuple[str, ...] = field(default=(), repr=False)


#: Settings of the workers of a local cluster (dask passes the config to the processes
#: it spawns). ``MALLOC_TRIM_THRESHOLD_``: dask sets 65536 in every worker; an explicit
#: threshold turns off glibc's dynamic mmap threshold, so every array temporary over
#: 128 KiB is mmap'd and unmapped again (points ran 15-20 % slower in a worker than
#: in-process); None unsets it, unless the user's own environment sets it, which dask
#: then keeps. ``profile``: the worker's statistical profiler samples the task thread's
#: stack every 10 ms, taking the GIL from our Python-level loops each time; off (the
#: dashboard's profile page is then empty).
_LOCAL_WORKER_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.worker.profile.enabled": False,
}

_SINGLE_THREAD_ENV = {name: "1" for name in (
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")}


@contextmanager
def _connect(scheduler: str | None, client: Any, n_workers: int) -> Iterator[Any]:
    """Yield a dask Client: the caller's, one to ``scheduler``, or a loopback LocalCluster."""
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as own:
            yield own
        return
    import dask

    with dask.config.set(_LOCAL_WORKER_CONFIG):
        with _workers_ignore_ctrl_c():
            cluster = LocalCluster(
                n_workers=n_workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                # loopback only, a free port: the scheduler's HTTP server (and, with bokeh,
                # the dashboard) never collides with another cluster on the default :8787
                dashboard_address="127.0.0.1:0",
                silence_logs=logging.ERROR,
                # one compute thread per worker process: BLAS and OpenMP pools sized for
                # the whole machine in every worker would oversubscribe the cores
                env=_SINGLE_THREAD_ENV,
            )
        with cluster, Client(cluster) as own:
            own.wait_for_workers(n_workers)
            yield own


@contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """Start the local cluster's processes with SIGINT ignored (a disposition they
    inherit), so that Ctrl-C reaches only this process: it cancels the work and closes the
    cluster, instead of every worker printing its own KeyboardInterrupt traceback. The
    handler of this process is restored as soon as the cluster is up."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _dashboard(client: Any, local: bool) -> str | None:
    # the scheduler always runs an HTTP server (listed as "dashboard"), but the dashboard
    # pages need bokeh; for a cluster started here, report a link only if bokeh is there
    import importlib.util

    if local and importlib.util.find_spec("bokeh") is None:
        return None
    try:
        if "dashboard" not in client.scheduler_info().get("services", {}):
            return None
        link = client.dashboard_link
    except Exception:  # noqa: BLE001 - no dashboard is not an error
        return None
    return str(link) if link else None


def _error_record(point_id: str, overrides: dict[str, Any], exc: BaseException | None,
                  tb: Any, attempts: int) -> dict[str, Any]:
    text = "".join(traceback.format_tb(tb)) if tb is not None else ""
    return {
        "point_id": point_id,
        "overrides": overrides,
        "error": type(exc).__name__ if exc is not None else "Cancelled",
        "message": str(exc) if exc is not None else "the task was cancelled",
        "traceback": text,
        "attempts": attempts,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def _check_tasks(tasks: Sequence[Task]) -> list[Task]:
    out: list[Task] = []
    seen: set[str] = set()
    for i, task in enumerate(tasks):
        if not isinstance(task, (tuple, list)) or len(task) != 3:
            raise ConfigError(f"task {i} must be (point_id, config, overrides), got {task!r}")
        pid, config, overrides = task
        check_point_id(pid)
        if pid in seen:
            raise ConfigError(f"point id {pid!r} appears twice; ids must be unique")
        if not isinstance(overrides, dict):
            raise ConfigError(f"task {pid!r}: overrides must be a dict, got {overrides!r}")
        seen.add(pid)
        out.append((pid, config, dict(overrides)))
    return out


def run_points(
    tasks: Sequence[Task],
    out: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    retries: int = 2,
    client: Any = None,
    runner: Runner | None = None,
    progress: bool = False,
    on_dashboard: Callable[[str], None] | None = None,
    description: str = "points",
    on_point: Callable[[str, dict[str, Any]], None] | None = None,
) -> PointsReport:
    """Compute the unfinished tasks on a dask cluster and write each summary as it finishes.

    Parameters
    ----------
    tasks : ``(point_id, config, overrides)`` triples; ``point_id`` names the folder
        ``out/points/<point_id>`` and must be unique (characters ``A-Za-z0-9._+-``).
    out : the output folder.
    scheduler : address of an existing scheduler (``tcp://host:8786``); default: start a
        local cluster of worker processes on the loopback interface.
    n_workers : local cluster size (default: the CPU count, at most the pending points).
    retries : how many times dask re-runs a point whose task raised; a point whose
        worker died is rescheduled up to ``distributed.scheduler.allowed-failures`` times.
    client : an existing :class:`distributed.Client` (then ``scheduler`` is ignored and
        nothing is started or closed).
    runner : ``runner(config, overrides) -> summary dict``; it runs on the workers and
        must be picklable (default :func:`run_summary`).
    progress : show a rich progress bar across points.
    on_dashboard : called with the dashboard address once the cluster is up, if any.
    description : label of the progress bar.
    on_point : called as ``(point_id, summary)`` on the client as each point finishes.

    Returns
    -------
    PointsReport
    """
    t_start = time.perf_counter()
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"retries must be a non-negative integer, got {retries!r}")
    if n_workers is not None and (isinstance(n_workers, bool) or not isinstance(n_workers, int)
                                  or n_workers < 1):
        raise ConfigError(f"n_workers must be a positive integer, got {n_workers!r}")
    checked = _check_tasks(tasks)
    out_dir = Path(out)
    points_dir = out_dir / "points"
    points_dir.mkdir(parents=True, exist_ok=True)
    body = runner if runner is not None else run_summary

    summaries: dict[str, dict[str, Any]] = {}
    skipped: list[str] = []
    pending: list[Task] = []
    for task in checked:
        done = finished_point(points_dir / task[0])
        if done is None:
            pending.append(task)
        else:
            summaries[task[0]] = done
            skipped.append(task[0])

    errors: dict[str, dict[str, Any]] = {}
    computed: list[str] = []
    dashboard: str | None = None
    if pending:
        workers = n_workers or max(1, min(os.cpu_count() or 1, len(pending)))
        with _connect(scheduler, client, workers) as dask_client, _bar(
            progress, description, len(checked), len(skipped)
        ) as advance:
            dashboard = _dashboard(dask_client, local=client is None and scheduler is None)
            if dashboard and on_dashboard is not None:
                on_dashboard(dashboard)
            computed = _submit_and_collect(dask_client, pending, body, retries, points_dir,
                                           summaries, errors, advance, on_point)
    return PointsReport(
        out=out_dir, summaries=summaries, errors=errors, computed=tuple(computed),
        skipped=tuple(skipped), dashboard=dashboard, wall_s=time.perf_counter() - t_start,
        order=tuple(t[0] for t in checked),
    )


def _submit_and_collect(client: Any, pending: list[Task], body: Runner, retries: int,
                        points_dir: Path, summaries: dict[str, dict[str, Any]],
                        errors: dict[str, dict[str, Any]],
                        advance: Callable[[bool], None],
                        on_point: Callable[[str, dict[str, Any]], None] | None = None
                        ) -> list[str]:
    from distributed import as_completed

    run_tag = uuid.uuid4().hex[:8]
    by_key: dict[str, Task] = {}
    futures = []
    for task in pending:
        pid, config, overrides = task
        future = client.submit(_execute, body, config, overrides, key=f"point-{pid}-{run_tag}",
                               retries=retries, pure=False)
        by_key[future.key] = task
        futures.append(future)
    computed: list[str] = []
    try:
        for future in as_completed(futures):
            pid, _config, overrides = by_key[future.key]
            point_dir = points_dir / pid
            if future.status == "finished":
                step = "fetching its result from the worker"
                try:
                    result = future.result()
                    step = f"writing {point_dir / SUMMARY}"
                    write_json_atomic(point_dir / SUMMARY, result["summary"])
                except Exception as exc:  # noqa: BLE001 - recorded, the sweep carries on
                    # the point computed but its summary was not saved: say so; the next
                    # run recomputes it, like a failed point
                    errors[pid] = _error_record(pid, overrides, exc, exc.__traceback__, 1)
                    errors[pid]["message"] = f"{step} failed: {errors[pid]['message']}"
                    write_json_atomic(point_dir / ERROR, errors[pid])
                    logger.warning("point %s finished but %s failed (%s: %s); recorded in %s, "
                                   "the next run recomputes it", pid, step, type(exc).__name__,
                                   exc, point_dir / ERROR)
                    advance(False)
                    continue
                (point_dir / ERROR).unlink(missing_ok=True)
                summaries[pid] = result["summary"]
                computed.append(pid)
                advance(True)
                if on_point is not None:
                    on_point(pid, result["summary"])
            else:
                failure = future.exception() if future.status == "error" else None
                tb = future.traceback() if future.status == "error" else None
                errors[pid] = _error_record(pid, overrides, failure, tb, retries + 1)
                write_json_atomic(point_dir / ERROR, errors[pid])
                logger.warning("point %s failed after %d attempts: %s", pid, retries + 1,
                               errors[pid]["message"])
                advance(False)
            future.release()
    except BaseException:
        client.cancel(futures)
        raise
    return computed


@contextmanager
def _bar(show: bool, description: str, total: int, done: int) -> Iterator[Callable[[bool], None]]:
    if not show:
        yield lambda ok: None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    failed = 0
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[failed]}"), TimeElapsedColumn(),
                  TimeRemainingColumn()) as bar:
        task = bar.add_task(description, total=total, completed=done, failed="")

        def advance(ok: bool) -> None:
            nonlocal failed
            failed += 0 if ok else 1
            bar.update(task, advance=1, failed=f"[red]{failed} failed" if failed else "")

        yield advance


#: Public name of the cluster connection used by :func:`run_points` (reused by
#: :func:`wdrmpc.experiments.reproduce` to run every experiment on one cluster).
connect = _connect
