"""The ``wdrmpc`` command line: a thin layer over the Python API.

Every message and help text is printed verbatim (no rich markup: config sections such
as ``[time]`` must survive), errors go to stderr as ``error: ...`` with exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="Wasserstein distributionally robust MPC for distribution grids.",
)

_CONFIG = typer.Argument(
    metavar="CONFIG", help="Built-in config name (paper-38bus, paper-94bus) or a TOML path.")
_UNSET = "Unset: the config's value."


def _version(value: bool) -> None:
    if value:
        from wdrmpc import __version__

        typer.echo(f"wdrmpc {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True,
        help="Print the version and exit.")] = False,
) -> None:
    """Wasserstein distributionally robust MPC for distribution grids."""


def _fail(exc: Exception | str) -> NoReturn:
    """Print ``error: <message>`` verbatim to stderr and exit with code 2."""
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(code=2)


def _check_out(out: Path) -> None:
    """Refuse an unusable output folder before any work (exit 2, naming it)."""
    from wdrmpc._io import prepare_output_dir
    from wdrmpc.errors import OutputError

    try:
        prepare_output_dir(out)
    except OutputError as exc:
        _fail(exc)


def _console(stderr: bool = False) -> Any:
    from rich.console import Console

    return Console(stderr=stderr, markup=False, highlight=False, emoji=False)


def parse_epsilon(text: str | None) -> float | str | None:
    """``--epsilon``: ``auto`` (kept as the string) or a radius in MW (l1 norm)."""
    if text is None:
        return None
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        _fail(f"--epsilon {text!r} is neither 'auto' nor a number (the Wasserstein radius, MW)")


TARGETS = ("joint", "individual")


def parse_target(text: str | None) -> str | None:
    """``--target``: ``joint`` or ``individual`` (None: the config's)."""
    if text is None:
        return None
    key = text.strip().lower()
    if key not in TARGETS:
        _fail(f"--target {text!r} must be one of {', '.join(TARGETS)}")
    return key


@app.command("run")
def run_cmd(
    config: Annotated[str, _CONFIG] = "paper-38bus",
    method: Annotated[str | None, typer.Option(
        help=f"wdr-mpc, saa-mpc, normal-mpc, static or deterministic. {_UNSET}")] = None,
    formulation: Annotated[str | None, typer.Option(
        help=f"projected, exact or lipschitz. {_UNSET}")] = None,
    out: Annotated[Path, typer.Option(
        help="Output folder (created; rerunning into it resumes a killed run).")] = Path(
        "results/run"),
    beta: Annotated[float | None, typer.Option(
        help=f"CVaR level, in (0, 1). {_UNSET}")] = None,
    epsilon: Annotated[str | None, typer.Option(
        help="Wasserstein radius of the PV error set, MW (l1 norm), or 'auto'. "
        f"{_UNSET}")] = None,
    target: Annotated[str | None, typer.Option(
        help=f"Reliability target of beta: joint or individual. {_UNSET}")] = None,
    guarantee: Annotated[str | None, typer.Option(
        help="Joint target's promise: marginal (beta on average over training draws) or "
        f"confident (beta on --confidence of the draws). {_UNSET}")] = None,
    confidence: Annotated[float | None, typer.Option(
        help=f"Share of training draws a confident run holds beta on, in (0, 1). {_UNSET}"
    )] = None,
    static_samples: Annotated[int | None, typer.Option(
        help=f"PV error samples N (days). {_UNSET}")] = None,
    dynamic_samples: Annotated[int | None, typer.Option(
        help=f"Historical disturbance sequences. {_UNSET}")] = None,
    tests: Annotated[int | None, typer.Option(
        help=f"Out-of-sample realisations per round. {_UNSET}")] = None,
    rounds: Annotated[int | None, typer.Option(
        help=f"Out-of-sample evaluation rounds. {_UNSET}")] = None,
    horizon: Annotated[int | None, typer.Option(
        help=f"MPC horizon Tc, slots. {_UNSET}")] = None,
    periods: Annotated[int | None, typer.Option(
        help=f"Receding-horizon periods Tl, slots. {_UNSET}")] = None,
    ev_model: Annotated[str | None, typer.Option(
        help="EV demand error model: uniform, poisson or acn (real ACN-Data days). "
        f"{_UNSET}")] = None,
    seed: Annotated[int | None, typer.Option(help=f"Random seed. {_UNSET}")] = None,
    no_ac: Annotated[bool, typer.Option(
        "--no-ac", help="Skip the AC power-flow check of the voltages.")] = False,
    ac_scenarios: Annotated[int | None, typer.Option(
        help="Realisations of the AC power-flow check (power-grid-model). "
        "Unset: min(1000, tests).")] = None,
    no_check: Annotated[bool, typer.Option(
        "--no-check", help="Skip the pre-flight feasibility check of the deterministic "
        "problem.")] = False,
) -> None:
    """Run one closed loop and its out-of-sample evaluation; write summary, data and figures.

    Options not given keep the config's value. Exit code 1 if a period's problem was
    infeasible and fell back to the soft problem (the summary says which limits; the
    full list is written to OUT/violations.csv), 2 for bad input.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.errors import WdrmpcError
    from wdrmpc.runner import run
    from wdrmpc.simulation import soft_report_lines

    console = _console()
    overrides: dict[str, Any] = {
        "beta": beta, "epsilon": parse_epsilon(epsilon), "static_samples": static_samples,
        "dynamic_samples": dynamic_samples, "tests": tests, "rounds": rounds,
        "horizon": horizon, "periods": periods, "seed": seed, "ev_model": ev_model,
        "guarantee": guarantee, "confidence": confidence,
    }
    parsed_target = parse_target(target)
    if parsed_target is not None:  # only then: configs without risk.target still work
        overrides["target"] = parsed_target
    try:
        cfg = with_overrides(load_config(config), method=method, formulation=formulation,
                             **overrides)
        _check_out(out)
        if not no_check:
            _preflight(cfg, config, console)
        with Progress(TextColumn("{task.description}", markup=False), BarColumn(),
                      MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                      transient=False) as bar:
            cal_task = None
            if cfg.risk.target == "joint" and cfg.risk.allocation == "conformal":
                cal_task = bar.add_task("calibrating the joint target (candidates)", total=None)
            task = bar.add_task(f"{cfg.name} {cfg.method.value} periods", total=cfg.time.periods)

            def tick(period: Any) -> None:
                if cal_task is not None:  # the calibration is over once periods run
                    done = next(t.completed for t in bar.tasks if t.id == cal_task)
                    bar.update(cal_task, total=done)
                bar.advance(task)

            def calibrated(j: int, n: int) -> None:
                if cal_task is not None:
                    bar.update(cal_task, completed=j)

            result = run(cfg, progress=tick, out=out, calibration_progress=calibrated,
                         ac_scenarios=0 if no_ac else ac_scenarios)
    except WdrmpcError as exc:
        _fail(exc)
    s = result.summary
    resume = result.loop.resumed_from
    if resume:
        how = ("restored from the checkpoint" if result.loop.resume_mode == "restored" else
               "re-solved (milliseconds each) so the solver state matches an uninterrupted run")
        where = out / "periods.json"
        head = (f"every period was already finished in {where}" if resume >= s["periods"]["count"]
                else f"resumed from period {resume} of {where}")
        console.print(f"{head}: periods 0-{resume - 1} {how}", soft_wrap=True)
    console.print(_summary_table(s))
    if "error" in s.get("ac", {}):
        console.print(f"AC check: {s['ac']['error']}", style="yellow", soft_wrap=True)
    lines = soft_report_lines(s["periods"]["soft_summary"], s["periods"]["count"],
                              str(out / "violations.csv"))
    for line in lines:
        console.print(line, style="yellow", soft_wrap=True)
    console.print(f"outputs in {out}")
    if lines:
        raise typer.Exit(code=1)


def _preflight(cfg: Any, name: str, console: Any) -> None:
    """Before stage 1: warn (and go on) if even the deterministic problem is infeasible."""
    from wdrmpc.preflight import check

    report = check(cfg, fixes=False)
    if report.feasible:
        return
    for line in report.lines():
        console.print(f"pre-flight: {line}", style="yellow", soft_wrap=True)
    console.print(f"pre-flight: `wdrmpc check {name}` says what would fix it; running anyway "
                  "(those periods fall back to the soft problem)", style="yellow",
                  soft_wrap=True)


def _summary_table(s: dict[str, Any]) -> Any:
    from rich.table import Table

    cfg = s.get("config", {})
    risk_cfg = cfg.get("risk", {})
    risk = s.get("risk", {})
    case = Path(s["case"]).name if Path(s["case"]).suffix else s["case"]  # a file: its name
    table = Table(title=f"{case}  {s['method']}  ({s['formulation']})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    beta = risk.get("beta", risk_cfg.get("beta"))
    eps = risk.get("epsilon_used", risk_cfg.get("epsilon"))
    target = risk.get("target", risk_cfg.get("target"))
    table.add_row("formulation", str(s["formulation"]))
    table.add_row("beta", f"{beta:g}" if isinstance(beta, float) else str(beta))
    table.add_row("epsilon (MW, l1)", f"{eps:g}" if isinstance(eps, float) else str(eps))
    if target is not None:
        table.add_row("reliability target", str(target))
    if target == "joint" and risk.get("guarantee") is not None:
        conf = risk.get("confidence")
        table.add_row("joint guarantee", str(risk["guarantee"]) + (
            f" ({conf:.0%} of training draws)" if conf else ""))
        if risk.get("box"):
            table.add_row("plan", "support box schedule")
        elif risk.get("level_used") is not None:
            table.add_row("per-row level 1 - beta_i", f"{risk['level_used']:g}")
        est = risk.get("estimate_joint")
        if est is not None:
            table.add_row("joint, held-out training days", f"{est:.4f}")
    rel = s["reliability"]
    for key in ("joint", "soc", "charging_power", "generator", "voltage"):
        table.add_row(f"reliability {key}", f"{rel[key]:.4f}")
    table.add_row("reliability joint, 95 % interval", f"+/- {rel['ci95']['joint']:.4f}")
    table.add_row("tests x rounds", f"{s['n_tests']} x {rel['n_rounds']}")
    ac = s.get("ac")
    if ac is not None and "error" in ac:
        table.add_row("AC check", "failed (summary.json: ac.error)")
    elif ac is not None:
        table.add_row(f"AC: voltage reliability ({ac['n_scenarios']} realisations)",
                      f"{ac['reliability_ac']:.4f}")
        table.add_row("AC: max |V_ac - V_lin| (p.u.)", f"{ac['max_abs_dv_pu']:.4f}")
        table.add_row("AC: lowest voltage (p.u.)", f"{ac['v_ac_min_pu']:.4f}")
    table.add_row("cost total ($)", f"{s['cost']['total']:.2f}")
    table.add_row("offline (s)", f"{s['timing']['offline_s']:.3f}")
    table.add_row("online per period, median (ms)",
                  f"{1e3 * s['timing']['online_s_per_period']:.1f}")
    table.add_row("soft-fallback periods", str(len(s["periods"]["soft"])))
    return table


@app.command("check")
def check_cmd(
    config: Annotated[str, _CONFIG] = "paper-38bus",
    periods: Annotated[int | None, typer.Option(
        help=f"Receding-horizon periods Tl, slots. {_UNSET}")] = None,
    horizon: Annotated[int | None, typer.Option(
        help=f"MPC horizon Tc, slots. {_UNSET}")] = None,
) -> None:
    """Pre-flight: is the deterministic problem feasible; if not, what blocks it and what
    would fix it (largest feasible load_scale, DG capacity missing, voltage margin).

    Exit code 0 if feasible in every period, 1 if not, 2 for bad input.
    """
    from wdrmpc.errors import WdrmpcError
    from wdrmpc.preflight import check

    try:
        report = check(config, periods=periods, horizon=horizon)
    except WdrmpcError as exc:
        _fail(exc)
    console = _console()
    for line in report.lines():
        console.print(line, soft_wrap=True)
    if not report.feasible:
        raise typer.Exit(code=1)


@app.command("data")
def data_cmd(
    config: Annotated[str, _CONFIG] = "paper-38bus",
    out: Annotated[Path, typer.Option(help="Output folder (created).")] = Path("results/data"),
    seed: Annotated[int | None, typer.Option(help=f"Random seed. {_UNSET}")] = None,
) -> None:
    """Write the scenario's profiles, PV error sets and disturbance set (CSV) and a figure."""
    import numpy as np

    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config, write_data_bundle
    from wdrmpc.errors import WdrmpcError

    try:
        cfg = with_overrides(load_config(config), seed=seed)
        _check_out(out)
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
    from wdrmpc.errors import WdrmpcError
    from wdrmpc.experiments import reproduce

    _check_out(out)
    try:
        written = reproduce(out, quick=quick, progress=typer.echo, scheduler=scheduler,
                            workers=workers)
    except WdrmpcError as exc:
        _fail(exc)
    typer.echo(f"report: {written['report_html']}")


def _register_optional_commands() -> None:
    from wdrmpc.sweep import sweep_cmd

    app.command("sweep", help="Run a sweep of closed-loop runs on dask.distributed "
                "(resumable).")(sweep_cmd)


_register_optional_commands()


def main() -> None:
    """Entry point of the ``wdrmpc`` console script."""
    app()


if __name__ == "__main__":
    main()
