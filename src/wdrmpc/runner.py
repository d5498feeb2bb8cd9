"""``wdrmpc.run``: one closed-loop run plus its out-of-sample evaluation, from Python.

The command line (``wdrmpc run``) is a thin layer over :func:`run`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wdrmpc._io import prepare_output_dir, write_json_atomic
from wdrmpc.config import ScenarioConfig, config_to_dict, load_config, with_overrides

__all__ = ["RunResult", "run"]


@dataclass(frozen=True, eq=False)
class RunResult:
    """Summary (plain data), trajectories (xarray Dataset) and plots of one run."""

    summary: dict[str, Any]
    loop: Any
    data: Any
    reliability: Any
    network: Any

    @property
    def trajectories(self) -> Any:
        """Applied actions and nominal states as an xarray Dataset (time, node, station...)."""
        return _trajectories(self)

    def plot_soc(self) -> Any:
        """SoC of each station with its tube bounds and the tightened set (a Figure)."""
        from wdrmpc.plots import plot_soc

        return plot_soc(self)

    def plot_charging_power(self) -> Any:
        """Nominal battery power with the tightened and physical limits (a Figure)."""
        from wdrmpc.plots import plot_charging_power

        return plot_charging_power(self)

    def plot_power(self) -> Any:
        """Demand, generation and PV over the run (a Figure)."""
        from wdrmpc.plots import plot_power

        return plot_power(self)

    def save(self, out: str | os.PathLike[str]) -> list[Path]:
        """Write ``summary.json``, ``trajectories.nc``, the PNG figures into ``out``, and
        ``violations.csv`` (every element that needed slack) if a period fell back."""
        out_dir = Path(out)
        out_dir.mkdir(parents=True, exist_ok=True)
        written = []
        path = out_dir / "summary.json"
        write_json_atomic(path, self.summary)
        written.append(path)
        nc = out_dir / "trajectories.nc"
        self.trajectories.to_netcdf(nc, engine="h5netcdf")
        written.append(nc)
        figures = [("power.png", self.plot_power)]
        if self.loop.config.stations:  # a grid without charging stations has no SoC
            figures += [("soc.png", self.plot_soc), ("charging_power.png",
                                                     self.plot_charging_power)]
        for name, plot in figures:
            plot().savefig(out_dir / name, dpi=110)
            written.append(out_dir / name)
        if self.summary["periods"]["soft"]:
            from wdrmpc.simulation import write_violations_csv

            written.append(write_violations_csv(self.loop, out_dir / "violations.csv"))
        else:  # not a stale list from an earlier run into the same folder
            (out_dir / "violations.csv").unlink(missing_ok=True)
        return written


def _trajectories(result: RunResult) -> Any:
    import xarray as xr

    loop = result.loop
    cfg: ScenarioConfig = loop.config
    spec = loop.spec
    tl = loop.pg.shape[0]
    stage1 = loop.stage1
    time_h = np.arange(tl) * cfg.time.dt_h
    edge_h = np.arange(tl + 1) * cfg.time.dt_h
    bus = np.asarray(result.network.bus_ids)
    station = [s.bus for s in cfg.stations]
    gen = [g.bus for g in cfg.generators]
    rule = gen + (["substation"] if cfg.grid.substation_in_decision_rule else [])
    ds = xr.Dataset(
        {
            "pg_mw": (("time", "generator"), loop.pg),
            "qg_mvar": (("time", "generator"), loop.qg),
            "alpha": (("time", "participant"), loop.alpha),
            "p_substation_mw": (("time",), loop.p0),
            "q_substation_mvar": (("time",), loop.q0),
            "v_pu": (("time", "node"), loop.v),
            "pb_mw": (("time", "station"), loop.pb),
            "soc_mwh": (("time_edge", "station"), loop.soc),
            "tube_lo_mwh": (("time_edge", "station"), np.asarray(stage1.lo)[: tl + 1]),
            "tube_hi_mwh": (("time_edge", "station"), np.asarray(stage1.hi)[: tl + 1]),
            "z_lo_mwh": (("time_edge", "station"), spec.z_lo[: tl + 1]),
            "z_hi_mwh": (("time_edge", "station"), spec.z_hi[: tl + 1]),
            "v_lo_mw": (("time", "station"), spec.v_lo[:tl]),
            "v_hi_mw": (("time", "station"), spec.v_hi[:tl]),
            "demand_mw": (("time",), spec.load_p_mw[:tl].sum(axis=1)),
            "pv_forecast_mw": (("time", "pv"), spec.pv_forecast_mw[:tl]),
            "ev_demand_pred_mw": (("time", "station"), spec.ev_demand_pred_mw[:tl]),
            "price_per_mwh": (("time",), spec.price_per_mwh[:tl]),
        },
        coords={
            "time": ("time", time_h, {"units": "h"}),
            "time_edge": ("time_edge", edge_h, {"units": "h"}),
            "node": ("node", bus),
            "station": ("station", station),
            "generator": ("generator", gen),
            "participant": ("participant", [str(r) for r in rule]),
            "pv": ("pv", [p.bus for p in cfg.pv]),
        },
        attrs={"case": cfg.case, "method": cfg.method.value,
               "formulation": cfg.solver.formulation.value, "seed": cfg.seed,
               "tube_mode": cfg.solver.tube_mode.value, "start_hour": cfg.time.start_hour},
    )
    return ds


def _ac_check(result: RunResult, n: int, seed: int) -> dict[str, Any]:
    """AC power flow of ``n`` realisations (own generator: the evaluation's is untouched)."""
    from wdrmpc.errors import WdrmpcError
    from wdrmpc.evaluation import ac_validate

    t0 = time.perf_counter()
    try:
        ac = ac_validate(result, n_scenarios=n, rng=np.random.default_rng(seed + 1)).as_dict()
    except WdrmpcError as exc:  # e.g. every flow diverged: the run's result still stands
        return {"n_scenarios": n, "error": str(exc), "total_s": time.perf_counter() - t0}
    for key in ("ac_s", "power_flows_per_s", "scenarios_per_s"):  # timing: in "timing"
        ac.pop(key, None)
    return ac


def _warn_ac_gap(ac: dict[str, Any], cfg: ScenarioConfig) -> None:
    """Warn when the AC power flow finds voltage violations LinDistFlow does not see."""
    import warnings

    if "error" in ac or ac.get("lin_ok_ac_violated", 0) == 0:
        return
    margin = cfg.grid.voltage_margin_pu
    need = float(ac["max_abs_dv_pu"])
    msg = (f"the AC power flow finds voltage violations the LinDistFlow plan does not see: "
           f"AC voltage reliability {ac['reliability_ac']:.4f} against "
           f"{ac['reliability_lin']:.4f} under LinDistFlow ({ac['lin_ok_ac_violated']} of "
           f"{ac['n_scenarios']} realisations; lowest AC voltage {ac['v_ac_min_pu']:.4f} p.u.); "
           f"max |V_ac - V_lin| = {need:.4f} p.u. against grid.voltage_margin_pu = "
           f"{margin:g}: raise it to about {np.ceil(need * 1000) / 1000:g} (docs/network.md)")
    ac["warning"] = msg
    warnings.warn(msg, stacklevel=3)


def run(
    config: str | os.PathLike[str] | ScenarioConfig = "paper-38bus",
    *,
    method: str | None = None,
    formulation: str | None = None,
    progress: Callable[[Any], None] | None = None,
    out: str | os.PathLike[str] | None = None,
    ac_scenarios: int | None = None,
    calibration_progress: Callable[[int, int], None] | None = None,
    **overrides: Any,
) -> RunResult:
    """Run one closed loop of the scenario and evaluate it out of sample.

    Parameters
    ----------
    config : a built-in name (``paper-38bus``, ``paper-94bus``), a TOML path or a config.
    method : ``wdr-mpc`` (default of the config), ``saa-mpc``, ``normal-mpc``, ``static``
        or ``deterministic``.
    formulation : ``projected`` (default), ``exact`` or ``lipschitz``.
    progress : called with each period's :class:`~wdrmpc.mpc.PeriodResult`.
    calibration_progress : joint target: called as ``(j, n)`` after each of the ``n``
        calibration candidates scored (the scan may stop before ``n``).
    out : if given, the outputs are written there (see :meth:`RunResult.save`), and every
        finished period is checkpointed to ``out/periods.json``: rerunning the same
        configuration into the same folder resumes a killed run where it stopped.
    ac_scenarios : test realisations of the AC check of the voltages (power-grid-model,
        with losses; ``summary["ac"]``); default ``min(1000, tests)``; 0 skips it.
    **overrides : ``beta``, ``epsilon``, ``static_samples``, ``dynamic_samples``,
        ``tests``, ``rounds``, ``horizon``, ``periods``, ``seed``, ``ev_model``.

    Returns
    -------
    RunResult
    """
    from wdrmpc.data import expand_pv_units, from_config
    from wdrmpc.evaluation import evaluate
    from wdrmpc.network import load_network
    from wdrmpc.simulation import closed_loop, soft_report

    t_start = time.perf_counter()
    cfg = expand_pv_units(with_overrides(load_config(config), method=method,
                                         formulation=formulation, **overrides))
    if out is not None:
        prepare_output_dir(out, what="out")
    network = load_network(cfg.case)
    cfg.validate_against(network.bus_ids, int(network.bus_ids[0]))
    rng = np.random.default_rng(cfg.seed)
    data = from_config(cfg, rng)
    checkpoint = Path(out) / "periods.json" if out is not None else None
    if cfg.risk.target == "joint":
        from wdrmpc.joint import plan_joint

        joint = plan_joint(cfg, network, data, progress=progress, checkpoint=checkpoint,
                           calibration_progress=calibration_progress)
        loop, risk, data = joint.loop, joint.risk, joint.data
    else:
        loop = closed_loop(cfg, network, data, progress=progress, checkpoint=checkpoint)
        risk = {"target": "individual", "beta": cfg.risk.beta, "epsilon": cfg.risk.epsilon,
                "epsilon_used": cfg.risk.radius,
                "allocation": {"method": "none: every row at 1 - beta"}}
    t_eval = time.perf_counter()
    rel = evaluate(loop, data, tests=cfg.risk.tests, rounds=cfg.risk.rounds, rng=rng)
    eval_s = time.perf_counter() - t_eval
    from wdrmpc.joint import in_sample_joint

    rel_dict = rel.as_dict()
    rel_dict["in_sample_joint"] = in_sample_joint(loop, data)
    online = loop.online_s
    soft = [
        {"t0": p.t0, "violations": list(p.violations)}
        for p in loop.periods if p.status.value == "soft"
    ]
    summary = {
        "case": cfg.case,
        "method": cfg.method.value,
        "formulation": cfg.solver.formulation.value,
        "seed": cfg.seed,
        "n_tests": cfg.risk.tests,
        "reliability": rel_dict,
        "risk": risk,
        "cost": loop.applied_cost(),
        "timing": {
            "offline_s": loop.offline_s,
            "stage1_s": loop.stage1_s,
            "precompute_s": loop.precompute_s,
            "build_s": loop.build_s,
            "online_s_per_period": float(np.median(online)),
            "online_s_max": float(online.max()),
            "solve_s_per_period": float(np.median([p.solve_s for p in loop.periods])),
            "evaluation_s": eval_s,
            "total_s": time.perf_counter() - t_start,
        },
        "periods": {
            "count": len(loop.periods),
            "soft": soft,
            "soft_summary": soft_report(loop),
            "objective": [p.objective for p in loop.periods],
        },
        "tube_mode": cfg.solver.tube_mode.value,
        # the voltage limits the LP keeps rows for (solver.voltage_rows; the others cannot
        # bind: docs/performance.md, "Thousands of nodes")
        "stage2": {"nodes": int(network.n_nodes),
                   "voltage_rows": int(loop.spec.row_nodes.size),
                   "voltage_rows_mode": cfg.solver.voltage_rows},
        "config": config_to_dict(cfg),
    }
    result = RunResult(summary=summary, loop=loop, data=data, reliability=rel, network=network)
    n_ac = min(1000, cfg.risk.tests) if ac_scenarios is None else int(ac_scenarios)
    if n_ac > 0:
        ac = _ac_check(result, n_ac, cfg.seed)
        timing: dict[str, Any] = summary["timing"]  # type: ignore[assignment]
        timing["ac_s"] = ac.pop("total_s")
        timing["total_s"] = time.perf_counter() - t_start
        summary["ac"] = ac
        _warn_ac_gap(ac, cfg)
    if out is not None:
        result.save(out)
    return result
