"""``wdrmpc sweep SPEC`` and ``wdrmpc fleet SPEC`` (registered by :mod:`wdrmpc.cli`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

__all__ = ["fleet_cmd", "sweep_cmd"]

#: ``--scheduler``, the same for a sweep and a fleet
_Scheduler = Annotated[str | None, typer.Option(
    help="Address of a running dask scheduler (default: a local cluster).")]


def sweep_cmd(
    spec: Annotated[Path, typer.Argument(
        metavar="SPEC", help="Sweep spec (TOML): base, seeds and [grid].")],
    out: Annotated[Path, typer.Option(help="Output folder (reused to resume).")] = Path(
        "results/sweep"
    ),
    scheduler: _Scheduler = None,
) -> None:
    """Run a parameter sweep on dask; rerun with the same --out to compute only missing points."""
    from rich.console import Console
    from rich.table import Table

    from wdrmpc._io import prepare_output_dir
    from wdrmpc.errors import WdrmpcError
    from wdrmpc.sweep._sweep import run_sweep

    # verbatim: messages quote config sections such as [grid] that markup would eat
    console = Console(markup=False, highlight=False, emoji=False)
    try:
        prepare_output_dir(out)
        result = run_sweep(
            spec, out, scheduler=scheduler, progress=True,
            on_dashboard=lambda link: console.print(f"Dask dashboard: {link}"),
        )
    except WdrmpcError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None
    except KeyboardInterrupt:
        done = len(list((out / "points").glob("*/summary.json")))
        typer.echo(f"interrupted: {done} finished point(s) are kept in {out / 'points'}; "
                   "rerun the same command to compute only the missing ones", err=True)
        raise typer.Exit(code=130) from None
    table = Table(title=f"sweep {spec}")
    table.add_column("points")
    table.add_column("count", justify="right")
    table.add_row("total", str(len(result.points)))
    table.add_row("computed now", str(len(result.computed)))
    table.add_row("already finished", str(len(result.skipped)))
    table.add_row("failed", str(len(result.errors)))
    console.print(table)
    for pid, err in result.errors.items():
        console.print(f"failed {pid}: {err['error']}: {err['message']} "
                      f"(see {out / 'points' / pid / 'error.json'})")
    console.print(f"results in {result.csv}; figures in {out / 'plots'}")
    if result.errors:
        raise typer.Exit(code=1)


def fleet_cmd(
    spec: Annotated[Path, typer.Argument(
        metavar="SPEC", help="Fleet spec (TOML): feeders and a [backtest] table.")],
    out: Annotated[Path, typer.Option(help="Output folder (reused to resume).")] = Path(
        "results/fleet"
    ),
    workers: Annotated[int | None, typer.Option(
        help="Local dask workers (default: the CPU count, at most the tasks).")] = None,
    scheduler: _Scheduler = None,
) -> None:
    """Run one backtest spec over many feeders on dask; rerun with the same --out to resume."""
    from rich.console import Console

    from wdrmpc._io import prepare_output_dir
    from wdrmpc.sweep._fleet import run_fleet

    console = Console(markup=False, highlight=False, emoji=False)
    prepare_output_dir(out)
    try:
        result = run_fleet(spec, out, scheduler=scheduler, n_workers=workers, progress=True,
                           on_task=console.print)
    except KeyboardInterrupt:
        done = len(list((out / "points").glob("*/summary.json")))
        typer.echo(f"interrupted: {done} finished task(s) and every finished day are kept "
                   f"under {out}/<feeder>/<plan>/days.jsonl; rerun the same command to "
                   "resume", err=True)
        raise typer.Exit(code=130) from None
    rep = result.report
    console.print(f"fleet: {len(rep.order)} tasks, {len(rep.computed)} computed now, "
                  f"{len(rep.skipped)} already finished, {len(rep.errors)} failed; "
                  f"{rep.wall_s:.1f} s")
    for pid, err in rep.errors.items():
        console.print(f"failed {pid}: {err['error']}: {err['message']} "
                      f"(see {out / 'points' / pid / 'error.json'})")
    console.print(f"per feeder and plan: {result.table}; each feeder's tables and figures in "
                  f"{out}/<feeder>/")
    if result.soft:
        console.print(f"exit 1: plans with soft-fallback days: {', '.join(result.soft)}")
    if rep.errors or result.soft:
        raise typer.Exit(code=1)
