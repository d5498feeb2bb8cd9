"""The ``wdrmpc`` command line: a thin layer over the Python API.

Every message and help text is printed verbatim (no rich markup: config sections such
as ``[time]`` must survive). Exit codes: 0 success, 1 the work finished but not cleanly
(a period fell back to the soft problem, the check found an infeasible period, a sweep
point failed), 2 bad input (``error: ...`` on stderr), 3 an internal error (a bug:
``internal error: ...`` and the traceback on stderr), 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, ParamSpec, TypeVar

import typer

from wdrmpc import families
from wdrmpc.config import BUILTIN_CONFIGS, Allocation, Target

if TYPE_CHECKING:
    from rich.console import Console

    from wdrmpc.config import ScenarioConfig
    from wdrmpc.data import Scenario
    from wdrmpc.mpc import PeriodResult
    from wdrmpc.summary import RunSummary

#: Exit codes of every command (docs/user-guide.md, "Exit codes").
EXIT_UNCLEAN = 1
EXIT_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130

_EXIT_CODES = (
    "Exit codes: 0 success; 1 finished, but a period fell back to the soft problem; "
    "2 bad input or an unusable --out; 3 internal error (a bug: please report it with the "
    "traceback); 130 interrupted."
)

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="Wasserstein distributionally robust MPC for distribution grids.",
)

_CONFIG = typer.Argument(
    metavar="CONFIG", help=f"Built-in config name ({', '.join(BUILTIN_CONFIGS)}) or a TOML "
    "path.")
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
    raise typer.Exit(code=EXIT_INPUT)


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _show_warning(message: Warning | str, category: type[Warning], filename: str,
                  lineno: int, file: Any = None, line: str | None = None) -> None:
    """A warning as ``warning: <message>`` on stderr (not Python's source line)."""
    typer.echo(f"warning: {message}", err=True)


def guarded(command: Callable[_P, _R]) -> Callable[_P, _R]:
    """Map what escapes a command to its exit code: a wdrmpc error (bad input) to 2, any
    other exception (a bug) to 3 with ``internal error: ...`` and the traceback; an LP
    with broken numbers (:class:`~wdrmpc.errors.SolverInputError`, raised after the input
    checks passed) to 3 with its message."""

    @functools.wraps(command)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        import click

        from wdrmpc.errors import SolverInputError, WdrmpcError

        try:
            with warnings.catch_warnings():
                warnings.showwarning = _show_warning
                return command(*args, **kwargs)
        except (typer.Exit, typer.Abort, click.exceptions.Exit,
                click.exceptions.ClickException, click.exceptions.Abort):
            raise
        except SolverInputError as exc:  # the input checks passed: broken numbers are a bug
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=EXIT_INTERNAL) from None
        except WdrmpcError as exc:
            _fail(exc)
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            raise typer.Exit(code=EXIT_INTERRUPTED) from None
        except Exception as exc:  # noqa: BLE001 - every other failure is a bug: say so
            import traceback

            typer.echo("".join(traceback.format_exception(exc)).rstrip(), err=True)
            typer.echo(f"internal error: {type(exc).__name__}: {exc}\n"
                       "This is a bug in wdrmpc, not in your input: please report it with the "
                       "command and the traceback above.", err=True)
            raise typer.Exit(code=EXIT_INTERNAL) from None

    return wrapper


def _check_out(out: Path) -> None:
    """Refuse an unusable output folder before any work (exit 2, naming it)."""
    from wdrmpc._io import prepare_output_dir
    from wdrmpc.errors import OutputError

    try:
        prepare_output_dir(out)
    except OutputError as exc:
        _fail(exc)


def _check_run_out(out: Path, cfg: ScenarioConfig, force: bool) -> None:
    """Refuse ``--out`` onto a finished run of another scenario (unless ``--force``)."""
    import json

    summary = out / "summary.json"
    if not force and summary.is_file():
        # the raw file, not wdrmpc.summary.read_summary: a summary of any version (or
        # none) names its scenario's config, and a guard must not fail on an old layout
        try:
            old = json.loads(summary.read_text(encoding="utf-8")).get("config", {})
        except (OSError, ValueError, AttributeError):
            old = {}
        name, case = old.get("name"), old.get("case")
        if name is not None and (name, case) != (cfg.name, cfg.case):
            _fail(f"--out {str(out)!r} holds a finished run of another scenario ({name!r} on "
                  f"{case!r}; this one is {cfg.name!r} on {cfg.case!r}); give another --out "
                  "(unset: results/<scenario name>) or --force to overwrite it")
    _check_out(out)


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


def parse_months(text: str | None) -> tuple[int, ...] | None:
    """``--pv-months``: months of the PV history, ``4-9``, ``6,7,8`` or ``4-6,9``."""
    if text is None:
        return None
    months: list[int] = []
    try:
        for part in text.replace(" ", "").split(","):
            lo, _, hi = part.partition("-")
            first, last = int(lo), int(hi or lo)
            if not 1 <= first <= last <= 12:
                raise ValueError
            months += range(first, last + 1)
    except ValueError:
        _fail(f"--pv-months {text!r}: give months 1-12 as a range or a list, e.g. 4-9 "
              "(April-September) or 6,7,8")
    return tuple(sorted(set(months)))


TARGETS = tuple(t.value for t in Target)


def parse_target(text: str | None) -> str | None:
    """``--target``: ``joint`` or ``individual`` (None: the config's)."""
    if text is None:
        return None
    key = text.strip().lower()
    if key not in TARGETS:
        _fail(f"--target {text!r} must be one of {', '.join(TARGETS)}")
    return key


@app.command("run", short_help="Run one closed loop and its out-of-sample evaluation.")
@guarded
def run_cmd(
    config: Annotated[str, _CONFIG] = "paper-38bus",
    method: Annotated[str | None, typer.Option(
        help=f"wdr-mpc, saa-mpc, normal-mpc, static or deterministic. {_UNSET}")] = None,
    formulation: Annotated[str | None, typer.Option(
        help=f"projected, exact or lipschitz. {_UNSET}")] = None,
    out: Annotated[Path | None, typer.Option(
        help="Output folder (created; rerunning into it resumes a killed run). Unset: "
        "results/<scenario name>.")] = None,
    force: Annotated[bool, typer.Option(
        "--force", help="Write into --out even if it holds a finished run of another "
        "scenario.")] = False,
    beta: Annotated[float | None, typer.Option(
        help=f"CVaR level, in (0, 1). {_UNSET}")] = None,
    epsilon: Annotated[str | None, typer.Option(
        help="Wasserstein radius of the PV error set, MW (l1 norm), or 'auto'. "
        f"{_UNSET}")] = None,
    target: Annotated[str | None, typer.Option(
        help=f"Reliability target of beta: joint or individual. {_UNSET}")] = None,
    guarantee: Annotated[str | None, typer.Option(
        help="Joint target's promise: marginal (split conformal: beta on average over "
        "draws, a theorem), confident (beta on --confidence of the draws, a theorem) or "
        f"cross-validated (an estimate, no guarantee). {_UNSET}")] = None,
    confidence: Annotated[float | None, typer.Option(
        help=f"Share of training draws a confident run holds beta on, in (0, 1). {_UNSET}"
    )] = None,
    calibration_share: Annotated[float | None, typer.Option(
        help="Share of the training days that calibrate a marginal or confident run (the "
        f"others fit the plan), in (0, 1). {_UNSET}")] = None,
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
    pv_months: Annotated[str | None, typer.Option(
        help="Months of the PV history whose days are the samples, e.g. 4-9 (183 days, "
        f"enough for --static-samples 100) or 6,7,8. {_UNSET}")] = None,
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

    Options not given keep the config's value. Exit code 0 success; 1 if a period's
    problem was infeasible and fell back to the soft problem (the summary says which
    limits; the full list is written to OUT/violations.csv); 2 for bad input or an
    unusable --out; 3 for an internal error (a bug); 130 if interrupted (rerun the same
    command to resume).
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import load_scenario
    from wdrmpc.errors import WdrmpcError
    from wdrmpc.preflight import check_memory
    from wdrmpc.runner import run
    from wdrmpc.simulation import soft_report_lines

    if ac_scenarios is not None and ac_scenarios < 0:
        _fail(f"--ac-scenarios {ac_scenarios} must be >= 0 (0, or --no-ac, skips the AC "
              "check)")
    console = _console()
    overrides: dict[str, Any] = {
        "beta": beta, "epsilon": parse_epsilon(epsilon), "static_samples": static_samples,
        "dynamic_samples": dynamic_samples, "tests": tests, "rounds": rounds,
        "horizon": horizon, "periods": periods, "seed": seed, "ev_model": ev_model,
        "guarantee": guarantee, "confidence": confidence,
        "calibration_share": calibration_share,
    }
    parsed_target = parse_target(target)
    if parsed_target is not None:  # only then: configs without risk.target still work
        overrides["target"] = parsed_target
    try:
        cfg = with_overrides(load_config(config), method=method, formulation=formulation,
                             **overrides)
        months = parse_months(pv_months)
        if months is not None:
            cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, pv_months=months))
        from wdrmpc.config import Guarantee
        from wdrmpc.joint import check_knob

        check_knob(cfg, None)  # a rolling run needs wdrmpc backtest: say so before any work
        if confidence is not None and cfg.risk.guarantee is not Guarantee.CONFIDENT:
            warnings.warn(f"--confidence {confidence:g} is the confident guarantee's; this run "
                          f"makes the {cfg.risk.guarantee.value} promise, which has no "
                          "confidence: add --guarantee confident, or drop --confidence",
                          stacklevel=2)
        if (calibration_share is not None
                and cfg.risk.guarantee not in (Guarantee.MARGINAL, Guarantee.CONFIDENT)):
            warnings.warn(f"--calibration-share {calibration_share:g} splits the days of the "
                          f"marginal and confident guarantees; the "
                          f"{cfg.risk.guarantee.value} one does not split them: drop "
                          "--calibration-share", stacklevel=2)
        out = Path("results") / cfg.name if out is None else out
        _check_run_out(out, cfg, force)
        # loaded once (the memory check before the arrays), for the pre-flight and the run
        scenario = load_scenario(cfg, before_data=check_memory)
        if not no_check:
            _preflight(scenario, config, console)
        with Progress(TextColumn("{task.description}", markup=False), BarColumn(),
                      MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                      transient=False) as bar:
            cal_task = None
            if cfg.risk.target is Target.JOINT and cfg.risk.allocation is Allocation.CONFORMAL:
                cal_task = bar.add_task("calibrating the joint target (candidates)", total=None)
            task = bar.add_task(f"{cfg.name} {cfg.method.value} periods", total=cfg.time.periods)

            def tick(period: PeriodResult) -> None:
                if cal_task is not None:  # the calibration is over once periods run
                    done = next(t.completed for t in bar.tasks if t.id == cal_task)
                    bar.update(cal_task, total=done)
                bar.advance(task)

            def calibrated(j: int, n: int) -> None:
                if cal_task is not None:
                    bar.update(cal_task, completed=j)

            result = run(scenario, progress=tick, out=out, calibration_progress=calibrated,
                         ac_scenarios=0 if no_ac else ac_scenarios)
    except WdrmpcError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        _interrupted(out)
    s = result.summary
    resume = result.loop.resumed_from
    if resume:
        how = ("restored from the checkpoint" if result.loop.resume_mode == "restored" else
               "re-solved (milliseconds each) so the solver state matches an uninterrupted run")
        where = out / "periods.json"
        head = (f"every period was already finished in {where}" if resume >= s.periods.count
                else f"resumed from period {resume} of {where}")
        console.print(f"{head}: periods 0-{resume - 1} {how}", soft_wrap=True)
    console.print(_summary_table(s))
    worst = _worst_unit(s)
    if worst is not None:
        console.print(worst, soft_wrap=True)
    if s.ac is not None and s.ac.failed:
        console.print(f"AC check: {s.ac.error}", style="yellow", soft_wrap=True)
    lines = soft_report_lines(s.periods.soft_summary, s.periods.count,
                              str(out / "violations.csv"))
    for line in lines:
        console.print(line, style="yellow", soft_wrap=True)
    console.print(f"outputs in {out}")
    if lines:
        raise typer.Exit(code=1)


def _interrupted(out: Path | None) -> NoReturn:
    """Ctrl-C: say what was kept and how to go on, exit 130."""
    if out is None:
        typer.echo("interrupted before any work: nothing was written", err=True)
    elif (out / "periods.json").is_file():
        typer.echo(f"interrupted: the finished periods are kept in {out / 'periods.json'}; "
                   "rerun the same command (same config, options and --out) to resume "
                   "from there", err=True)
    else:
        typer.echo(f"interrupted: no period was checkpointed in {out}; rerun the same "
                   "command to start again", err=True)
    raise typer.Exit(code=EXIT_INTERRUPTED)


def _preflight(scenario: Scenario, name: str, console: Console) -> None:
    """Before stage 1: warn (and go on) if even the deterministic problem is infeasible."""
    from wdrmpc.preflight import check

    report = check(scenario, fixes=False)
    if report.feasible:
        return
    for line in report.lines():
        console.print(f"pre-flight: {line}", style="yellow", soft_wrap=True)
    console.print(f"pre-flight: `wdrmpc check {name}` says what would fix it; running anyway "
                  "(those periods fall back to the soft problem)", style="yellow",
                  soft_wrap=True)


def _worst_unit(s: RunSummary) -> str | None:
    """The unit violated in the most out-of-sample realisations, in words (None: none is)."""
    per_unit = s.reliability.violated_per_element or {}
    worst = max(((e.share, e.element, fam) for fam, es in per_unit.items() for e in es),
                default=None)
    if worst is None or worst[0] <= 0:
        return None
    share, element, fam = worst
    return (f"most often violated unit: {element} ({fam}), in {share:.4f} of the "
            "realisations (summary.json: reliability.violated_per_element)")


def _summary_table(s: RunSummary) -> Any:
    from rich.table import Table

    from wdrmpc.joint import KnobCalibrationSummary

    risk = s.risk
    case = Path(s.case).name if Path(s.case).suffix else s.case  # a file: its name
    table = Table(title=f"{case}  {s.method.value}  ({s.formulation.value})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    beta, eps = risk.beta, risk.epsilon_used
    table.add_row("formulation", s.formulation.value)
    table.add_row("beta", f"{beta:g}" if isinstance(beta, float) else str(beta))
    table.add_row("epsilon (MW, l1)", f"{eps:g}" if isinstance(eps, float) else str(eps))
    table.add_row("reliability target", risk.target)
    if risk.joint and risk.guarantee is not None:
        conf = risk.confidence
        table.add_row("joint guarantee", risk.guarantee + (
            f" ({conf:.0%} of training draws)" if conf else ""))
        if risk.box:
            table.add_row("plan", "support box schedule")
        elif risk.level_used is not None:
            table.add_row("per-row level 1 - beta_i", f"{risk.level_used:g}")
        if risk.estimate_joint is not None:
            table.add_row("joint, held-out training days", f"{risk.estimate_joint:.4f}")
        cal = risk.calibration
        if isinstance(cal, KnobCalibrationSummary) and cal.promise is not None:
            table.add_row("promise", cal.promise)
            if cal.stability is not None:
                st = cal.stability
                table.add_row("fold plans' held-out loss (min-max)",
                              f"{st.fold_loss_min:.4f}-{st.fold_loss_max:.4f}")
                if st.cost_gap is not None:
                    table.add_row("fold plans vs deployed: cost, first setpoints",
                                  f"{100 * st.cost_gap:.2f} %, {st.dispatch_gap_mw:.4f} MW")
    rel = s.reliability
    for key in ("joint", *families.names()):
        value = getattr(rel, key)
        if value is not None:  # a family the grid has (voltage_unbalance: three phases)
            table.add_row(f"reliability {key}", f"{value:.4f}")
    interval = (rel.interval95 or {}).get("joint")
    if interval is not None:  # Wilson's, over the independent draws (the test days)
        table.add_row("reliability joint, 95 % interval (Wilson)",
                      f"[{interval[0]:.4f}, {interval[1]:.4f}]")
        draws = (rel.interval_draws or {}).get("joint")
        if draws is not None:  # the test days, as independent draws (docs/user-guide.md)
            table.add_row("independent draws of the interval", str(draws))
    else:  # a summary from before the Wilson interval
        table.add_row("reliability joint, 95 % interval", f"+/- {rel.ci95['joint']:.4f}")
    if rel.n_test_days:  # the PV errors of every test are one of these days
        table.add_row("held-out PV test days", str(rel.n_test_days))
    table.add_row("(day, EV sequence) pairs: tests x rounds", f"{s.n_tests} x {rel.n_rounds}")
    ac = s.ac
    if ac is not None and ac.failed:
        table.add_row("AC check", "failed (summary.json: ac.error)")
    elif ac is not None:
        table.add_row(f"AC: voltage reliability ({ac.n_scenarios} realisations)",
                      f"{ac.reliability_ac:.4f}")
        table.add_row("AC: max |V_ac - V_lin| (p.u.)", f"{ac.max_abs_dv_pu:.4f}")
        table.add_row("AC: lowest voltage (p.u.)", f"{ac.v_ac_min_pu:.4f}")
    table.add_row("cost total ($)", f"{s.cost.total:.2f}")
    table.add_row("offline (s)", f"{s.timing.offline_s:.3f}")
    table.add_row("online per period, median (ms)",
                  f"{1e3 * s.timing.online_s_per_period:.1f}")
    table.add_row("soft-fallback periods", str(len(s.periods.soft)))
    return table


@app.command("check", short_help="Pre-flight: is the deterministic problem feasible, "
             "what would fix it.")
@guarded
def check_cmd(
    config: Annotated[str, _CONFIG] = "paper-38bus",
    periods: Annotated[int | None, typer.Option(
        help=f"Receding-horizon periods Tl, slots. {_UNSET}")] = None,
    horizon: Annotated[int | None, typer.Option(
        help=f"MPC horizon Tc, slots. {_UNSET}")] = None,
) -> None:
    """Pre-flight: is the deterministic problem feasible; if not, what blocks it and what
    would fix it (largest feasible load_scale, DG capacity missing, voltage margin).

    Exit code 0 if feasible in every period, 1 if not, 2 for bad input, 3 for an
    internal error (a bug).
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


@app.command("data", short_help="Write the scenario's profiles and uncertainty sets (CSV) "
             "and a figure.")
@guarded
def data_cmd(
    config: Annotated[str, _CONFIG] = "paper-38bus",
    out: Annotated[Path | None, typer.Option(
        help="Output folder (created). Unset: results/<scenario name>/data.")] = None,
    seed: Annotated[int | None, typer.Option(help=f"Random seed. {_UNSET}")] = None,
) -> None:
    """Write the scenario's profiles, PV error sets and disturbance set (CSV) and a figure."""
    import numpy as np

    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config, write_data_bundle
    from wdrmpc.errors import WdrmpcError

    try:
        cfg = with_overrides(load_config(config), seed=seed)
        folder = Path("results") / cfg.name / "data" if out is None else out
        _check_out(folder)
        data = from_config(cfg, np.random.default_rng(cfg.seed))
        for path in write_data_bundle(data, folder):
            typer.echo(str(path))
    except WdrmpcError as exc:
        _fail(exc)


@app.command("reproduce", short_help="Reproduce the paper's tables and figures, for both cases.")
@guarded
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
    from wdrmpc.backtest import backtest_cmd
    from wdrmpc.sweep import fleet_cmd, sweep_cmd

    app.command("backtest", help="Live a span of dated days: each day planned on the days "
                "behind it, then run against the day as it came (resumable).",
                short_help="Run a rolling backtest over dated days (resumable).")(
        guarded(backtest_cmd))
    app.command("fleet", help="Run one backtest spec over many feeders on dask.distributed "
                "(resumable).", short_help="Run a backtest over a fleet of feeders on dask "
                "(resumable).")(guarded(fleet_cmd))

    app.command("sweep", help="Run a sweep of closed-loop runs on dask.distributed "
                "(resumable).", short_help="Run a sweep of closed-loop runs on dask "
                "(resumable).")(guarded(sweep_cmd))


_register_optional_commands()


def main() -> None:
    """Entry point of the ``wdrmpc`` console script."""
    app()


if __name__ == "__main__":
    main()
