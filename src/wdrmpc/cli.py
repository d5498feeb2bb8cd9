"""The ``wdrmpc`` command line: a thin layer over the Python API."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Wasserstein distributionally robust MPC for distribution grids.",
)

_CONFIG = typer.Argument(help="Built-in config name (paper-38bus, paper-94bus) or a TOML path.")


def _fail(exc: Exception) -> None:
    from rich.console import Console

    Console(stderr=True).print(f"[bold red]error:[/] {exc}")
    raise typer.Exit(code=2)


@app.command("run")
def run_cmd(
    config: Annotated[str, _CONFIG] = "paper-38bus",
    method: Annotated[str | None, typer.Option(help="wdr-mpc, saa-mpc, normal-mpc, static, "
                                               "deterministic")] = None,
    formulation: Annotated[str | None, typer.Option(help="projected, exact or lipschitz")] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results/run"),
    beta: Annotated[float | None, typer.Option(help="CVaR level.")] = None,
    epsilon: Annotated[float | None, typer.Option(help="Wasserstein radius.")] = None,
    static_samples: Annotated[int | None, typer.Option(help="PV error samples N.")] = None,
    dynamic_samples: Annotated[int | None, typer.Option(help="Disturbance sequences.")] = None,
    tests: Annotated[int | None, typer.Option(help="Out-of-sample tests.")] = None,
    horizon: Annotated[int | None, typer.Option(help="MPC horizon Tc.")] = None,
    periods: Annotated[int | None, typer.Option(help="Receding-horizon periods Tl.")] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed.")] = None,
    ev_model: Annotated[str | None, typer.Option(help="EV disturbances: uniform, poisson or "
                                                 "acn (real ACN-Data days).")] = None,
) -> None:
    """Run one closed loop and its out-of-sample evaluation; write summary, data and figures."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.errors import WdrmpcError
    from wdrmpc.runner import run

    console = Console()
    overrides: dict[str, Any] = {
        "beta": beta, "epsilon": epsilon, "static_samples": static_samples,
        "dynamic_samples": dynamic_samples, "tests": tests, "horizon": horizon,
        "periods": periods, "seed": seed, "ev_model": ev_model,
    }
    try:
        cfg = with_overrides(load_config(config), method=method, formulation=formulation,
                             **overrides)
        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), console=console, transient=False) as bar:
            task = bar.add_task(f"{cfg.name} {cfg.method.value} periods", total=cfg.time.periods)

            def tick(period: Any) -> None:
                bar.advance(task)
                if period.status.value != "optimal":
                    console.print(f"[yellow]period {period.t0}: hard problem infeasible; "
                                  f"soft fallback applied: {'; '.join(period.violations)}")

            result = run(cfg, progress=tick, out=out)
    except WdrmpcError as exc:
        _fail(exc)
        return
    s = result.summary
    table = Table(title=f"{s['case']}  {s['method']}  ({s['formulation']})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    rel = s["reliability"]
    for key in ("joint", "soc", "charging_power", "generator", "voltage"):
        table.add_row(f"reliability {key}", f"{rel[key]:.4f}")
    table.add_row("reliability joint, 95 % interval", f"+/- {rel['ci95']['joint']:.4f}")
    table.add_row("tests x rounds", f"{s['n_tests']} x {rel['n_rounds']}")
    table.add_row("cost total ($)", f"{s['cost']['total']:.2f}")
    table.add_row("offline (s)", f"{s['timing']['offline_s']:.3f}")
    table.add_row("online per period, median (ms)",
                  f"{1e3 * s['timing']['online_s_per_period']:.1f}")
    table.add_row("soft-fallback periods", str(len(s["periods"]["soft"])))
    console.print(table)
    console.print(f"outputs in {out}")


@app.command("data")
def data_cmd(
    config: Annotated[str, _CONFIG] = "paper-38bus",
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results/data"),
    seed: Annotated[int | None, typer.Option(help="Random seed.")] = None,
) -> None:
    """Write the scenario's profiles, PV error sets and disturbance set (CSV) and a figure."""
    import numpy as np

    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config, write_data_bundle
    from wdrmpc.errors import WdrmpcError

    try:
        cfg = with_overrides(load_config(config), seed=seed)
        data = from_config(cfg, np.random.default_rng(cfg.seed))
        for path in write_data_bundle(data, out):
            typer.echo(str(path))
    except WdrmpcError as exc:
        _fail(exc)


@app.command("reproduce")
def reproduce_cmd(
    quick: Annotated[bool, typer.Option(
        "--quick", help="Small counts: every table and figure in a few minutes.")] = False,
    out: Annotated[Path, typer.Option(
        help="Output folder (reused to resume: finished points are cached).")] = Path(
        "results/reproduce"),
    workers: Annotated[int, typer.Option(
        help="Local dask workers (1 keeps the timing tables free of contention).")] = 1,
    scheduler: Annotated[str | None, typer.Option(
        help="Address of a running dask scheduler (default: a local cluster).")] = None,
) -> None:
    """Reproduce the paper's tables I-IV, figures 2-7 and the report, for both cases."""
    from wdrmpc.experiments import reproduce

    written = reproduce(out, quick=quick, progress=typer.echo, scheduler=scheduler,
                        workers=workers)
    typer.echo(f"report: {written['report_html']}")


def _register_optional_commands() -> None:
    from wdrmpc.sweep._cli import sweep_cmd

    app.command("sweep", help="Run a sweep of closed-loop runs on dask.distributed "
                "(resumable).")(sweep_cmd)


_register_optional_commands()


def main() -> None:
    """Entry point of the ``wdrmpc`` console script."""
    app()


if __name__ == "__main__":
    main()
