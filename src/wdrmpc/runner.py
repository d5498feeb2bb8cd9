"""``wdrmpc.run``: one closed-loop run plus its out-of-sample evaluation, from Python.

The command line (``wdrmpc run``) is a thin layer over :func:`run`.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc._io import prepare_output_dir, write_atomic, write_json_atomic
from wdrmpc.config import (
    Method,
    ScenarioConfig,
    Target,
    config_to_dict,
    load_config,
    with_overrides,
)
from wdrmpc.families import THERMAL, present
from wdrmpc.outputs import trajectories, write_netcdf
from wdrmpc.summary import (
    ACSection,
    CostSection,
    PeriodsSection,
    RegulatorsSection,
    ReliabilitySection,
    RiskSection,
    RunSummary,
    SoftPeriod,
    Stage2Section,
    TimingSection,
)

if TYPE_CHECKING:
    import xarray as xr
    from matplotlib.figure import Figure

    from wdrmpc.data import Scenario, ScenarioData
    from wdrmpc.evaluation import Reliability
    from wdrmpc.network import Network, PhaseNetwork
    from wdrmpc.simulation import ClosedLoop

__all__ = ["RunResult", "RunSummary", "run"]


@dataclass(frozen=True, eq=False)
class RunResult:
    """Summary (:class:`~wdrmpc.summary.RunSummary`), trajectories (xarray Dataset) and
    plots of one run."""

    summary: RunSummary
    loop: ClosedLoop
    data: ScenarioData
    reliability: Reliability
    network: Network | PhaseNetwork
    #: the AC check's lowest and highest voltage per (period, node), or None
    ac_voltages: tuple[np.ndarray, np.ndarray] | None = None
    _cache: dict[str, xr.Dataset] = dataclasses.field(default_factory=dict, init=False,
                                                      repr=False)

    @property
    def trajectories(self) -> xr.Dataset:
        """Applied actions and nominal states as an xarray Dataset (time, node, station...)."""
        if "trajectories" not in self._cache:  # built once: every figure reads it
            self._cache["trajectories"] = trajectories(self)
        return self._cache["trajectories"].copy(deep=False)

    def plot_soc(self) -> Figure:
        """SoC of each station with its tube bounds and the tightened set (a Figure)."""
        from wdrmpc.plots import plot_soc

        return plot_soc(self)

    def plot_charging_power(self) -> Figure:
        """Nominal battery power with the tightened and physical limits (a Figure)."""
        from wdrmpc.plots import plot_charging_power

        return plot_charging_power(self)

    def plot_power(self) -> Figure:
        """Demand, generation and PV over the run (a Figure)."""
        from wdrmpc.plots import plot_power

        return plot_power(self)

    def plot_voltage(self) -> Figure:
        """Voltages along the feeder and over the day, the plan's and the AC check's, with
        the limits (a Figure)."""
        from wdrmpc.plots import plot_voltage

        return plot_voltage(self)

    def plot_violations(self) -> Figure:
        """Share of out-of-sample realisations violating each family per hour (a Figure)."""
        from wdrmpc.plots import plot_violations

        return plot_violations(self)

    def plot_thermal(self) -> Figure:
        """The most loaded rated branches over the day against their ratings (a Figure)."""
        from wdrmpc.plots import plot_thermal

        return plot_thermal(self)

    def plot_generators(self) -> Figure:
        """Each DG's output and the substation import against their limits (a Figure)."""
        from wdrmpc.plots import plot_generators

        return plot_generators(self)

    def save(self, out: str | os.PathLike[str]) -> list[Path]:
        """Write ``trajectories.nc``, the PNG figures, ``violations.csv`` (every element that
        needed slack, if a period fell back) and, last, ``summary.json`` into ``out``.

        Each file appears whole (written under a temporary name, then renamed), and an
        earlier run's summary is removed first: a ``summary.json`` in the folder means
        every other output of the same run is there too.
        """
        out_dir = Path(out)
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / "summary.json"
        path.unlink(missing_ok=True)
        written = []
        nc = out_dir / "trajectories.nc"
        write_atomic(nc, functools.partial(write_netcdf, self.trajectories))
        written.append(nc)
        figures = [("power.png", self.plot_power), ("voltage.png", self.plot_voltage),
                   ("generators.png", self.plot_generators),
                   ("violations_by_hour.png", self.plot_violations)]
        if THERMAL in present(self.loop.spec):  # a grid with rated branches
            figures.append(("thermal.png", self.plot_thermal))
        if self.loop.config.stations:  # a grid without charging stations has no SoC
            figures += [("soc.png", self.plot_soc), ("charging_power.png",
                                                     self.plot_charging_power)]
        for name, plot in figures:
            write_atomic(out_dir / name, functools.partial(_savefig, plot()))
            written.append(out_dir / name)
        if self.summary.periods.soft:
            from wdrmpc.simulation import write_violations_csv

            written.append(write_violations_csv(self.loop, out_dir / "violations.csv"))
        else:  # not a stale list from an earlier run into the same folder
            (out_dir / "violations.csv").unlink(missing_ok=True)
        write_json_atomic(path, self.summary.as_dict())
        written.append(path)
        return written


def _savefig(fig: Figure, path: Path) -> None:
    fig.savefig(path, dpi=110, format="png")


def _ac_unbalance(rel: ReliabilitySection, ac: ACSection) -> ReliabilitySection:
    """The reliability with the unbalance judged by the AC check where it judged it
    (``ac.unbalance_reliability_ac``), the LinDist3Flow estimate kept as
    ``voltage_unbalance_lindist3flow``; as it was otherwise."""
    if ac.unbalance_reliability_ac is None or rel.voltage_unbalance is None:
        return rel
    return dataclasses.replace(rel, voltage_unbalance=ac.unbalance_reliability_ac,
                               voltage_unbalance_lindist3flow=rel.voltage_unbalance)


def _ac_check(result: RunResult, n: int, seed: int
              ) -> tuple[ACSection, float, tuple[np.ndarray, np.ndarray] | None]:
    """AC power flow of ``n`` realisations (own generator: the evaluation's is untouched):
    the summary's ``ac``, its wall time (s) and the per-(period, node) voltage envelope."""
    from wdrmpc.errors import WdrmpcError
    from wdrmpc.evaluation import ac_validate

    t0 = time.perf_counter()
    try:
        val = ac_validate(result, n_scenarios=n, rng=np.random.default_rng(seed + 1))
    except WdrmpcError as exc:  # e.g. every flow diverged: the run's result still stands
        return ACSection(n_scenarios=n, error=str(exc)), time.perf_counter() - t0, None
    ac = {k: v for k, v in val.as_dict().items()  # the times go to the summary's timing
          if k not in ("ac_s", "total_s", "power_flows_per_s", "scenarios_per_s")}
    envelope = None
    if val.v_node_min_pu is not None and val.v_node_max_pu is not None:
        envelope = (val.v_node_min_pu, val.v_node_max_pu)
    return ACSection.from_dict(ac, "summary.ac"), val.total_s, envelope


def _regulators(loop: ClosedLoop) -> RegulatorsSection | None:
    """The regulators' section of a run with ``grid.regulators = "operate"``."""
    plan = loop.taps
    if plan is None:
        return None
    tl = plan.periods
    caps = plan.schedule.capacitor_states[:tl]
    return RegulatorsSection(
        linearise_at=loop.config.grid.linearise_at, names=plan.schedule.regulators,
        tap_operations=tuple(int(v) for v in plan.tap_operations),
        taps=tuple(tuple(int(v) for v in row) for row in plan.period_taps),
        capacitor_switchings=tuple(int(v) for v in (np.diff(caps, axis=0) != 0).sum(axis=0)),
        problems=plan.n_sets)


def _warn_ac_gap(ac: ACSection, cfg: ScenarioConfig) -> ACSection:
    """Warn when the AC check fails realisations LinDistFlow holds, naming the cause: AC
    voltages outside the limits (raise the margin) or AC flows that diverged (counted as
    failures; a margin cannot mend those); the section with the warning."""
    import warnings

    if ac.failed or not ac.lin_ok_ac_violated:
        return ac
    margin = cfg.grid.voltage_margin_pu
    need = float(ac.max_abs_dv_pu or 0.0)
    diverged = int(ac.diverged or 0)
    head = (f"the AC check fails realisations the LinDistFlow plan holds: AC voltage "
            f"reliability {ac.reliability_ac:.4f} against {ac.reliability_lin:.4f} under "
            f"LinDistFlow ({ac.lin_ok_ac_violated} of {ac.n_scenarios} realisations)")
    flows = f"{diverged} of {int(ac.n_scenarios or 0) * int(ac.n_periods or 0)} AC flows"
    if not ac.max_violation_ac_pu:  # no converged AC voltage outside the limits
        msg = (f"{head}; none of their converged AC voltages leaves the limits (lowest "
               f"{ac.v_ac_min_pu:.4f}, highest {ac.v_ac_max_pu:.4f} p.u.), but {flows} "
               "diverged and count as failures: the AC engine, not the margin, is what to "
               "look at (docs/network.md)")
    else:
        also = f"; besides, {flows} diverged and count as failures" if diverged else ""
        msg = (f"{head}; lowest AC voltage {ac.v_ac_min_pu:.4f} p.u., max |V_ac - V_lin| "
               f"= {need:.4f} p.u. against grid.voltage_margin_pu = {margin:g}: raise it "
               f"to about {np.ceil(need * 1000) / 1000:g} (docs/network.md){also}")
    warnings.warn(msg, stacklevel=3)
    return dataclasses.replace(ac, warning=msg)


def run(
    config: str | os.PathLike[str] | ScenarioConfig | Scenario = "paper-38bus",
    *,
    method: str | None = None,
    formulation: str | None = None,
    progress: Callable[[Any], None] | None = None,
    out: str | os.PathLike[str] | None = None,
    ac_scenarios: int | None = None,
    calibration_progress: Callable[[int, int], None] | None = None,
    knob: float | None = None,
    **overrides: Any,
) -> RunResult:
    """Run one closed loop of the scenario and evaluate it out of sample.

    Parameters
    ----------
    config : a built-in name (``paper-38bus``, ``paper-94bus``), a TOML path, a config, or a
        :class:`~wdrmpc.data.Scenario` already loaded (:func:`~wdrmpc.data.load_scenario`;
        then ``method``, ``formulation`` and ``overrides`` must be left out).
    method : ``wdr-mpc`` (default of the config), ``saa-mpc``, ``normal-mpc``, ``static``
        or ``deterministic``.
    formulation : ``projected`` (default), ``exact`` or ``lipschitz``.
    progress : called with each period's :class:`~wdrmpc.mpc.PeriodResult`.
    calibration_progress : joint target: called as ``(j, n)`` after each of the ``n``
        calibration candidates scored (the scan may stop before ``n``).
    out : if given, the outputs are written there (see :meth:`RunResult.save`), and every
        finished period is checkpointed to ``out/periods.json``: rerunning the same
        configuration into the same folder resumes a killed run where it stopped.
    knob : ``risk.guarantee = "rolling"`` only: the online knob the day is planned at
        (:class:`~wdrmpc.joint.RollingRiskControl`; ``wdrmpc backtest`` moves it).
    ac_scenarios : test realisations of the AC check of the voltages (power-grid-model,
        with losses; ``summary.ac``); default ``min(1000, tests)``; 0 skips it.
    **overrides : ``beta``, ``epsilon``, ``static_samples``, ``dynamic_samples``,
        ``tests``, ``rounds``, ``horizon``, ``periods``, ``seed``, ``ev_model``.

    Returns
    -------
    RunResult
    """
    from wdrmpc.data import Scenario, load_scenario
    from wdrmpc.dro import AllocationSummary
    from wdrmpc.errors import ConfigError
    from wdrmpc.evaluation import evaluate
    from wdrmpc.mpc import PeriodStatus
    from wdrmpc.preflight import check_memory, check_operating_point
    from wdrmpc.simulation import closed_loop, soft_report

    t_start = time.perf_counter()
    if ac_scenarios is not None and (isinstance(ac_scenarios, bool) or not isinstance(
            ac_scenarios, (int, np.integer)) or ac_scenarios < 0):
        raise ConfigError(f"ac_scenarios (--ac-scenarios) = {ac_scenarios!r} must be a whole "
                          "number >= 0 (0, or --no-ac, skips the AC check)")
    from wdrmpc.joint import check_knob

    if isinstance(config, Scenario):
        check_knob(config.config, knob)
        given = {k: v for k, v in {"method": method, "formulation": formulation,
                                   **overrides}.items() if v is not None}
        if given:
            raise ConfigError(f"run(scenario, ...): {sorted(given)} cannot change a scenario "
                              "already loaded; apply them to its config and load it again")
        scenario = config
        if out is not None:
            prepare_output_dir(out, what="out")
    else:
        cfg = with_overrides(load_config(config), method=method, formulation=formulation,
                             **overrides)
        check_knob(cfg, knob)  # before any work: a rolling run needs the days before it
        if out is not None:
            prepare_output_dir(out, what="out")
        # the memory check before the arrays: a named error, not swap
        scenario = load_scenario(cfg, before_data=check_memory)
    cfg, network, data = scenario.config, scenario.network, scenario.data
    check_operating_point(cfg, network)  # a load the linear model cannot carry: say so
    rng = scenario.evaluation_rng()
    checkpoint = Path(out) / "periods.json" if out is not None else None
    deterministic = cfg.method is Method.DETERMINISTIC
    if cfg.risk.target is Target.JOINT and deterministic and cfg.risk.auto_epsilon:
        # the perfect-forecast reference has no margins to calibrate: nothing reads a radius
        cfg = dataclasses.replace(cfg, risk=dataclasses.replace(cfg.risk, epsilon=0.0))
    if cfg.risk.target is Target.JOINT and not deterministic:
        from wdrmpc.joint import plan_joint

        joint = plan_joint(cfg, network, data, progress=progress, checkpoint=checkpoint,
                           calibration_progress=calibration_progress, knob=knob)
        loop, risk, data = joint.loop, joint.risk, joint.data
    else:
        loop = closed_loop(cfg, network, data, progress=progress, checkpoint=checkpoint)
        risk = {"target": cfg.risk.target, "beta": cfg.risk.beta, "epsilon": cfg.risk.epsilon,
                "epsilon_used": cfg.risk.radius,
                "allocation": AllocationSummary(method="none: every row at 1 - beta")}
    t_eval = time.perf_counter()
    rel = evaluate(loop, data, tests=cfg.risk.tests, rounds=cfg.risk.rounds, rng=rng)
    eval_s = time.perf_counter() - t_eval
    from wdrmpc.evaluation import in_sample_joint

    online = loop.online_s
    summary = RunSummary(
        case=cfg.case, method=cfg.method, formulation=cfg.solver.formulation, seed=cfg.seed,
        n_tests=cfg.risk.tests,
        reliability=ReliabilitySection.from_dict(
            {**rel.as_dict(), "in_sample_joint": in_sample_joint(loop, data)},
            "summary.reliability"),
        risk=RiskSection.from_dict(risk, "summary.risk"),
        cost=CostSection.from_dict(loop.applied_cost(), "summary.cost"),
        timing=TimingSection(
            offline_s=loop.offline_s, stage1_s=loop.stage1_s,
            precompute_s=loop.precompute_s, build_s=loop.build_s,
            online_s_per_period=float(np.median(online)),
            online_s_max=float(online.max()),
            solve_s_per_period=float(np.median([p.solve_s for p in loop.periods])),
            evaluation_s=eval_s, total_s=time.perf_counter() - t_start),
        periods=PeriodsSection(
            count=len(loop.periods),
            soft=tuple(SoftPeriod(t0=p.t0, violations=tuple(str(v) for v in p.violations))
                       for p in loop.periods if p.status is PeriodStatus.SOFT),
            soft_summary=soft_report(loop),
            objective=tuple(p.objective for p in loop.periods)),
        tube_mode=cfg.solver.tube_mode,
        # the voltage limits the LP keeps rows for (solver.voltage_rows; the others cannot
        # bind: docs/performance.md, "Thousands of nodes")
        stage2=Stage2Section(nodes=int(network.n_nodes),
                             voltage_rows=int(loop.spec.row_nodes.size),
                             voltage_rows_mode=cfg.solver.voltage_rows),
        config=config_to_dict(cfg),
        regulators=_regulators(loop),
    )
    result = RunResult(summary=summary, loop=loop, data=data, reliability=rel, network=network)
    n_ac = min(1000, cfg.risk.tests) if ac_scenarios is None else int(ac_scenarios)
    if n_ac > 0:
        ac, ac_s, envelope = _ac_check(result, n_ac, cfg.seed)
        ac = _warn_ac_gap(ac, cfg)
        timing = dataclasses.replace(summary.timing, ac_s=ac_s,
                                     total_s=time.perf_counter() - t_start)
        result = dataclasses.replace(
            result, ac_voltages=envelope,
            summary=dataclasses.replace(summary, timing=timing, ac=ac,
                                        reliability=_ac_unbalance(summary.reliability, ac)))
    if out is not None:
        result.save(out)
    return result
