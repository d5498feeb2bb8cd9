"""``wdrmpc backtest CONFIG`` (registered by :mod:`wdrmpc.cli`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

__all__ = ["backtest_cmd"]


def _finished_days(folder: Path) -> int:
    from wdrmpc.backtest._loop import DAYS_FILE

    path = folder / DAYS_FILE
    return max(len(path.read_text(encoding="utf-8").splitlines()) - 1, 0) if path.is_file() else 0


def _plans(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split(",") if p.strip())


def backtest_cmd(
    config: Annotated[str, typer.Argument(
        metavar="CONFIG", help="Built-in config name or a TOML path.")] = "paper-38bus",
    window: Annotated[int, typer.Option(
        help="Training window W: the days just before each day.")] = 30,
    start: Annotated[str | None, typer.Option(
        help="First day (ISO date). Unset: the first day with a whole window.")] = None,
    end: Annotated[str | None, typer.Option(
        help="Last day (ISO date). Unset: the history's last day.")] = None,
    plans: Annotated[str, typer.Option(
        help="Comma-separated plans run on the same days: rolling, marginal, cross-validated, "
        "confident, "
        "per-row, box, deterministic.")] = "rolling,per-row,box",
    step: Annotated[float, typer.Option(
        help="The rolling guarantee's step gamma (knob ladder steps per unit of loss).")] = 2.0,
    theta_start: Annotated[float | None, typer.Option(
        help="The rolling knob before the first day. Unset: the marginal calibration's "
        "choice on the first window.")] = None,
    ev_draws: Annotated[int, typer.Option(
        help="Extra EV draws per day for the day's estimate.")] = 100,
    stride: Annotated[int, typer.Option(
        help="Plan every STRIDE-th day (not with the rolling plan).")] = 1,
    year: Annotated[int | None, typer.Option(
        help="Calendar year the built-in typical year is dated in. Unset: 2025 (SimBench: "
        "2016).")] = None,
    beta: Annotated[float | None, typer.Option(help="Unset: the config's value.")] = None,
    seed: Annotated[int | None, typer.Option(help="Unset: the config's value.")] = None,
    out: Annotated[Path | None, typer.Option(
        help="Output folder (reused to resume). Unset: results/backtest-<name>.")] = None,
    progress: Annotated[bool, typer.Option(help="Show progress bars.")] = True,
) -> None:
    """Live a span of dated days: each day planned on the W days behind it, then run
    against the day as it came; rerun with the same --out to resume."""
    from rich.console import Console
    from rich.table import Table

    from wdrmpc._io import prepare_output_dir
    from wdrmpc.backtest._loop import span_of
    from wdrmpc.backtest._run import backtest
    from wdrmpc.backtest._settings import BacktestSettings
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import dated_history, load_scenario

    console = Console(markup=False, highlight=False, emoji=False)
    settings = BacktestSettings(window=window, start=start, end=end, plans=_plans(plans),
                                step=step, theta_start=theta_start, ev_draws=ev_draws,
                                year=year, stride=stride)
    scenario = load_scenario(with_overrides(load_config(config), beta=beta, seed=seed))
    folder = out if out is not None else Path("results") / f"backtest-{scenario.config.name}"
    prepare_output_dir(folder)
    history = dated_history(scenario.config, year=settings.year)
    first, last = span_of(history, settings)
    n_days = len(range(first, last + 1, settings.stride))
    report: Any = None
    if progress:
        from rich.progress import Progress

        bar = Progress(console=Console(stderr=True, markup=False, highlight=False))
        tasks = {p: bar.add_task(f"{scenario.config.name} {p}", total=n_days)
                 for p in settings.plans}

        def report(plan: str, rec: dict[str, Any]) -> None:
            bar.update(tasks[plan], advance=1)

        bar.start()
    try:
        result = backtest(scenario, settings, out=folder, progress=report, history=history)
    except KeyboardInterrupt:
        kept = ", ".join(f"{p} {_finished_days(folder / p)}" for p in settings.plans)
        typer.echo(f"interrupted: finished days kept in {folder}/<plan>/days.jsonl ({kept} "
                   f"of {n_days}); rerun the same command to resume", err=True)
        raise typer.Exit(code=130) from None
    finally:
        if progress:
            bar.stop()
    summary = result.summary()
    table = Table(title=f"backtest {scenario.config.name}: {result.span[0]} .. "
                  f"{result.span[1]}, W = {window} days, beta = {scenario.config.risk.beta:g}")
    for col in ("plan", "days", "held", "share held (Wilson 95 %*)", "cost ($)", "soft days",
                "time (s)"):
        table.add_column(col, justify="left" if col == "plan" else "right")
    for plan, rec in summary["plans"].items():
        lo, hi = rec["ci95"]
        table.add_row(plan, str(rec["days"]), str(rec["held"]),
                      f"{rec['share_held']:.4f} [{lo:.3f}, {hi:.3f}]", f"{rec['cost']:.2f}",
                      str(rec["soft_days"]), f"{rec['time_s']:.1f}")
    console.print(table)
    console.print("* as if the days were independent: nominal (violations cluster with the "
                  "weather; the rolling knob reacts to past days). Days are judged on the "
                  "plan's network model, without an AC check.")
    rolling = summary["plans"].get("rolling", {}).get("bounds")
    if rolling:
        adv = rolling["bound_in_advance"]
        console.print(
            f"rolling guarantee (theorem, docs/backtest.md): share of violated days "
            f"{rolling['share_violated']:.4f} <= {max(rolling['bound_realised'], 0.0):.4f} "
            "(bound (1), "
            f"from the knob's own record); bound (2) fixed in advance: "
            + ("void: a day planned at the box failed" if math.isnan(adv) else f"{adv:.4f}"))
    console.print(f"outputs in {folder}")
    soft = {p: rec["soft_days"] for p, rec in summary["plans"].items() if rec["soft_days"]}
    if soft:
        console.print("exit 1: soft-fallback days (a period needed slack; violations.csv of a "
                      "single run names them): "
                      + ", ".join(f"{p} {n}" for p, n in soft.items()))
        raise typer.Exit(code=1)
