"""Pre-flight feasibility check (``wdrmpc check CONFIG``): can the grid be operated at all?

Before stage 2 of a run, :func:`check` solves the *deterministic* problem of every period
(the perfect-forecast reference: no DR-CVaR margins, no tube, the configured limits and
profiles). Every uncertain method only adds margins to it, so if it is infeasible, every
method falls back to the soft problem in those periods. The check then says

* what blocks it: the limits the least-penalty soft problem has to violate, per family,
  with the buses, the clock hours and the amount in units (p.u., MW, MWh);
* what would fix it, each found by bisection on the deterministic problem with the rest
  of the config as it is: the largest feasible ``grid.load_scale``; the DG capacity
  missing (MW added to every configured DG's ``p_max_mw``); the largest voltage margin
  (``grid.voltage_margin_pu``) that can be kept.

A feasible deterministic problem does not guarantee a feasible WDR-MPC run: the margins
still need room (a smaller ``risk.epsilon`` or ``risk.beta`` gives them more).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.config import Method, ScenarioConfig, Target, load_config

if TYPE_CHECKING:
    from wdrmpc.data import Scenario

__all__ = ["CheckReport", "available_memory", "check", "check_memory", "check_operating_point",
           "memory_estimate", "model_load_limit"]

_BISECT_STEPS = 14


@dataclass(frozen=True)
class CheckReport:
    """Outcome of :func:`check` (plain data; ``lines()`` is the console text)."""

    config: str
    feasible: bool
    periods: int
    infeasible_periods: tuple[int, ...]
    #: per violated family: count, buses, clock hours, worst element (as soft_report)
    blocking: dict[str, Any] = field(default_factory=dict)
    load_scale: float = 1.0
    max_load_scale: float | None = None
    #: the load_scale search stopped at its cap, feasible there: the true limit is higher
    max_load_scale_capped: bool = False
    #: a three-phase feeder: the load_scale beyond which LinDist3Flow has no operating
    #: point (:func:`model_load_limit`); the search's cap when below 4x the configured one
    model_load_limit: float | None = None
    #: an infeasible check searched the load scale (max_load_scale None: none helped)
    load_scale_searched: bool = False
    dg_missing_mw: float | None = None  # per DG; inf: no DG capacity fixes it
    voltage_margin_pu: float = 0.0
    max_voltage_margin_pu: float | None = None
    error: str | None = None  # even the soft problem failed (hard limits: substation, Q)

    def as_dict(self) -> dict[str, Any]:
        """The report as plain data (JSON-serialisable)."""
        return dataclasses.asdict(self)

    def lines(self) -> list[str]:
        """The report for the console: at most a screen."""
        out = [f"{self.config}: deterministic problem (no margins, no tube) over "
               f"{self.periods} periods"]
        if self.feasible:
            out.append("feasible in every period.")
            if self.max_load_scale is not None:
                at_least = ">= " if self.max_load_scale_capped else ""
                cap = " (still feasible there, where the search stops)" if at_least else ""
                limit = self.model_load_limit
                if at_least and limit is not None and self.max_load_scale >= 0.99 * limit:
                    cap = (f" (still feasible there; the linear model has no operating point "
                           f"beyond load_scale {limit:.3g}, where the search stops)")
                out.append(f"largest feasible grid.load_scale: {at_least}"
                           f"{self.max_load_scale:.3g} (configured {self.load_scale:g}){cap}")
            out.append("The uncertain methods add DR-CVaR margins and SoC tubes on top; if a "
                       "run still falls back, lower risk.epsilon or risk.beta.")
            return out
        if self.error is not None:
            out.append(f"infeasible even with every soft limit relaxed: {self.error}")
            out.append("the hard limits (substation import, DG reactive power, battery "
                       "power) cannot be met: check grid.substation_p_min_mw/p_max_mw and "
                       "the generators' q limits")
            return out
        periods = ", ".join(str(t) for t in self.infeasible_periods[:12])
        more = ", ..." if len(self.infeasible_periods) > 12 else ""
        out.append(f"INFEASIBLE in {len(self.infeasible_periods)} of {self.periods} periods "
                   f"({periods}{more}); the least violation that would be needed:")
        for family, info in sorted(self.blocking.items()):
            w = info["worst"]
            buses = ", ".join(str(b) for b in info["buses"][:8])
            if len(info["buses"]) > 8:
                buses += f" (+{len(info['buses']) - 8})"
            out.append(f"  {family}: at {info['element']} {buses}, {info['hours']}; worst "
                       f"{w['amount']:.3g} {w['unit']} at {w['element']} {w['bus']}, "
                       f"{w['clock']}")
        if (self.max_load_scale, self.dg_missing_mw, self.max_voltage_margin_pu) != (
                None, None, None) or self.load_scale_searched:
            out.append("what would fix it (each alone, the rest of the config unchanged):")
        if self.max_load_scale is not None:
            out.append(f"  grid.load_scale <= {self.max_load_scale:.3g} "
                       f"(configured {self.load_scale:g})")
        elif self.load_scale_searched:
            out.append(f"  no grid.load_scale down to {self.load_scale / 1000:.3g} (1/1000 of "
                       "the configured one) is feasible: the load is not what blocks it")
        if self.dg_missing_mw is not None:
            if np.isfinite(self.dg_missing_mw):
                out.append(f"  {self.dg_missing_mw:.3g} MW more p_max_mw on every configured "
                           "DG (or more DGs near the buses above)")
            else:
                out.append("  no amount of capacity on the configured DGs (the limits are "
                           "voltage limits far from them: add DGs near the buses above)")
        if self.max_voltage_margin_pu is not None:
            out.append(f"  grid.voltage_margin_pu <= {self.max_voltage_margin_pu:.3g} p.u. "
                       f"(configured {self.voltage_margin_pu:g}: that AC margin cannot be "
                       "kept)")
        return out


#: Python, numpy, the solver and a network: what a run holds before its arrays.
_BASE_BYTES = 300e6
_EVAL_CHUNK, _VIOLATION_CHUNK = 25000, 16384  # wdrmpc.evaluation.evaluate's blocks


def memory_estimate(cfg: ScenarioConfig, n_nodes: int, *, evaluation: bool = True) -> float:
    """Bytes the largest arrays of a run of ``cfg`` on ``n_nodes`` nodes take (a rough,
    conservative estimate; every term grows with the slots ``periods + horizon``).

    The terms: the PV error days laid over the run (training and test, every unit), the
    disturbance sequences (every station), the joint target's per-row sorted samples
    (every voltage row and slot), and, with ``evaluation``, the larger of one block of
    out-of-sample realisations and the in-sample pairs (every training day with up to
    500 training sequences, evaluated at once). On paper-38bus (per-row target, 1000
    tests, one round) it says 423 MB at 100 periods and 751 MB at 400, where the peak
    resident memory measured 330 MB and 560 MB (the in-sample pairs dominate).
    """
    import calendar

    n_slots = cfg.time.periods + cfg.time.horizon
    r, n_st = max(len(cfg.pv), 1), len(cfg.stations)
    days = sum(calendar.monthrange(2023, m)[1] for m in cfg.data.pv_months)
    n_train = cfg.risk.static_samples
    per_slot = 8.0 * (2 * max(days, n_train + 1) * r + 2 * cfg.risk.dynamic_samples * n_st)
    if cfg.risk.target is Target.JOINT:
        per_slot += 8.0 * 4 * max(n_nodes - 1, 1) * (n_train + r)
    if evaluation:
        pairs = n_train * min(cfg.risk.dynamic_samples, 500)
        per_slot += 8.0 * max(_block(min(cfg.risk.tests, _EVAL_CHUNK), r, n_st),
                              _block(pairs, r, n_st))
    return _BASE_BYTES + per_slot * n_slots


def _block(n: int, r: int, n_st: int) -> float:
    """Numbers per slot of evaluating ``n`` realisations: their disturbances, and per
    block of the violation pass a transposed copy and the features ``[u; s; K e]``."""
    c = min(n, _VIOLATION_CHUNK)
    return float(n * n_st + c * n_st + c * (r + 1 + n_st))


def available_memory() -> float | None:
    """Bytes of memory available to a new allocation now (Linux ``MemAvailable``, else
    the physical memory), or None where neither can be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def check_memory(cfg: ScenarioConfig, n_nodes: int, *, evaluation: bool = True,
                 available: float | None = None) -> None:
    """Refuse a run whose arrays would not fit in memory, before any is allocated
    (:class:`~wdrmpc.errors.ConfigError` naming the sizes and the largest periods that fit).
    """
    from wdrmpc.errors import ConfigError

    avail = available_memory() if available is None else available
    need = memory_estimate(cfg, n_nodes, evaluation=evaluation)
    if avail is None or need <= avail:
        return
    per_slot = (need - _BASE_BYTES) / (cfg.time.periods + cfg.time.horizon)
    fit = int((avail - _BASE_BYTES) / per_slot) - cfg.time.horizon
    hint = (f"lower time.periods (--periods) to at most {fit}" if fit >= 1 else
            "lower risk.tests (--tests) or risk.dynamic_samples (--dynamic-samples)")
    raise ConfigError(
        f"time.periods = {cfg.time.periods} needs about {_size(need)} of memory "
        f"({cfg.time.periods + cfg.time.horizon} slots x {len(cfg.pv)} PV units, "
        f"{len(cfg.stations)} stations, {n_nodes} nodes, risk.tests = {cfg.risk.tests}, "
        f"risk.dynamic_samples = {cfg.risk.dynamic_samples}), more than the "
        f"{_size(avail)} available; {hint}, or run it on a larger machine")


def model_load_limit(network: Any) -> tuple[float, int] | None:
    """The ``grid.load_scale`` at which a three-phase feeder's linearisation point leaves
    the model, and the phase node where it does first; None: a single-phase network (its
    LinDistFlow model is linearised at 1 p.u., at every load) or no load that lowers a
    voltage.

    Stage 2 linearises each phase's magnitude at LinDist3Flow's ``|V|^2`` at the feeder's
    fixed injections and its loads x ``load_scale`` (``w``, affine in the scale: ``w(s) =
    a - s b``). Where some ``w`` reaches 0 the tangent ``v_ref + (w - v_ref^2) / (2 v_ref)``
    divides by zero and the LP would hold infinite coefficients: the limit is the smallest
    ``a / b`` over the nodes with ``b > 0`` (exclusive).
    """
    limit: tuple[float, int] | None = network.linear_load_limit()
    return limit


def _node_name(network: Any, node: int) -> str:
    """A phase node of a feeder in words: ``phase b of bus 890``."""
    letter = {1: "a", 2: "b", 3: "c"}.get(int(network.node_phase[node]),
                                          str(network.node_phase[node]))
    half = int(network.node_half[node])  # a split-phase secondary's half, 1 or 2 (else 0)
    where = f"phase {letter}" + (f" (half {half})" if half else "")
    return f"{where} of bus {network.buses[int(network.node_bus[node])]}"


def check_operating_point(cfg: ScenarioConfig, network: Any) -> None:
    """Refuse a ``grid.load_scale`` beyond :func:`model_load_limit` before any LP is built
    (:class:`~wdrmpc.errors.ConfigError` naming the phase node, its ``|V|^2`` and the
    largest scale the model holds); a single-phase network passes."""
    from wdrmpc.errors import ConfigError

    found = model_load_limit(network)
    scale = cfg.grid.load_scale
    if found is None or scale < found[0]:
        return
    limit, node = found
    from wdrmpc.network import lindist3flow

    w = lindist3flow(network, network.p_fixed - scale * network.p_load,
                     network.q_fixed - scale * network.q_load, squared=True)[node]
    raise ConfigError(
        f"grid.load_scale = {scale:g} is beyond what the feeder's linear model can carry: at "
        f"its loads x {scale:g} (the point LinDist3Flow is linearised at) |V|^2 at "
        f"{_node_name(network, node)} would be {w:.3g} p.u. (no operating point: the "
        f"voltage reaches 0 at load_scale {limit:.3g}); set grid.load_scale below "
        f"{limit:.3g} (with it below, `wdrmpc check` says the largest feasible one)")


def _size(n_bytes: float) -> str:
    return f"{n_bytes / 1e12:.3g} TB" if n_bytes >= 1e12 else f"{n_bytes / 1e9:.3g} GB"


class _Problem:
    """The deterministic stage-2 problem of a config, rebuilt cheaply for other values."""

    def __init__(self, scenario: Scenario) -> None:
        from wdrmpc.mpc import run_stage1

        cfg = scenario.config  # its PV units expanded (data.pv_units = "simbench")
        # no margins and no tube: the risk settings do not enter (radius 0, per-row target);
        # the data do not depend on them either, so the run's scenario serves as it is
        self.cfg = dataclasses.replace(
            cfg, method=Method.DETERMINISTIC,
            risk=dataclasses.replace(cfg.risk, target=Target.INDIVIDUAL, epsilon=0.0))
        self.network = scenario.network
        self.data = scenario.data
        self.stage1 = run_stage1(self.cfg, self.data)

    def variant(self, *, load_scale: float | None = None, dg_extra_mw: float = 0.0,
                margin: float | None = None) -> ScenarioConfig:
        cfg = self.cfg
        grid = cfg.grid
        if load_scale is not None:
            grid = dataclasses.replace(grid, load_scale=load_scale)
        if margin is not None:
            grid = dataclasses.replace(grid, voltage_margin_pu=margin)
        gens = tuple(dataclasses.replace(g, p_max_mw=g.p_max_mw + dg_extra_mw)
                     for g in cfg.generators)
        return dataclasses.replace(cfg, grid=grid, generators=gens)

    def solve(self, cfg: ScenarioConfig) -> list[Any]:
        """Every period's result, each period from the configured initial SoC plan."""
        from wdrmpc.mpc import build_spec, prepare
        from wdrmpc.simulation import run_periods

        data = self.data  # the demand profile's shape: load_scale enters in the spec
        # the deterministic method: no DR margins and no feedback margins; every voltage
        # row that can bind, so that the report names each
        spec = build_spec(cfg, self.network, data, self.stage1.sets)
        model = prepare(cfg, self.network, data, stage1=self.stage1, spec=spec,
                        dominance=False).model
        return run_periods(model, cfg)[0]

    def feasible(self, cfg: ScenarioConfig) -> bool:
        from wdrmpc.errors import InfeasibleError
        from wdrmpc.mpc import PeriodStatus

        try:
            return all(p.status is PeriodStatus.OPTIMAL for p in self.solve(cfg))
        except InfeasibleError:
            return False


def _bisect(ok: Any, good: float, bad: float) -> float:
    """The boundary between ``good`` (ok) and ``bad`` (not ok), on the good side."""
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (good + bad)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good


def _blocking(periods: list[Any], cfg: ScenarioConfig) -> dict[str, Any]:
    from wdrmpc.simulation import clock_time

    fams: dict[str, Any] = {}
    for p in periods:
        for v in p.violation_details:  # every step: a later step can block a period
            f = fams.setdefault(v.limit, {"element": v.element, "buses": set(),
                                           "slots": set(), "worst": None})
            f["buses"].add(v.bus)
            f["slots"].add(v.slot)
            if f["worst"] is None or v.amount > f["worst"]["amount"]:
                f["worst"] = {"element": v.element, "bus": v.bus, "slot": v.slot,
                              "amount": v.amount, "unit": v.unit,
                              "clock": clock_time(v.slot, cfg.time.start_hour, cfg.time.dt_h)}
    for f in fams.values():
        slots = sorted(f.pop("slots"))
        f["buses"] = sorted(f["buses"], key=lambda b: (isinstance(b, str), b))  # names last
        runs: list[list[int]] = []
        for t in slots:  # contiguous runs of slots as clock ranges
            if runs and t == runs[-1][1]:
                runs[-1][1] = t + 1
            else:
                runs.append([t, t + 1])
        f["hours"] = ", ".join(
            f"{clock_time(a, cfg.time.start_hour, cfg.time.dt_h)}-"
            f"{clock_time(b, cfg.time.start_hour, cfg.time.dt_h)}" for a, b in runs[:4]
        ) + (", ..." if len(runs) > 4 else "")
        f["slots"] = slots
    return fams


def check(
    config: str | os.PathLike[str] | ScenarioConfig | Scenario, *, fixes: bool = True,
    **overrides: Any,
) -> CheckReport:
    """Solve the deterministic problem of every period and say what blocks it.

    Parameters
    ----------
    config : a built-in name, a TOML path, a :class:`~wdrmpc.config.ScenarioConfig`, or a
        :class:`~wdrmpc.data.Scenario` already loaded (``wdrmpc run`` hands its own; no
        ``overrides`` then).
    fixes : also search the largest feasible ``load_scale``, the missing DG capacity and
        the largest voltage margin (a few dozen more deterministic solves, about a
        second on the built-in cases); ``False``: feasibility and the blocking limits only.
    **overrides : as for :func:`wdrmpc.run` (``periods``, ``horizon``, ...).
    """
    from wdrmpc.config import with_overrides
    from wdrmpc.data import Scenario, load_scenario
    from wdrmpc.errors import ConfigError, InfeasibleError

    if isinstance(config, Scenario):
        if overrides:
            raise ConfigError(f"check(scenario, ...): {sorted(overrides)} cannot change a "
                              "scenario already loaded; apply them to its config")
        scenario, name = config, config.config.name
    else:
        cfg = with_overrides(load_config(config), **overrides)
        name = cfg.name if not isinstance(config, (str, os.PathLike)) else str(config)
        scenario = load_scenario(cfg, before_data=functools.partial(check_memory,
                                                                    evaluation=False))
    cfg = scenario.config
    check_operating_point(cfg, scenario.network)
    found = model_load_limit(scenario.network)
    limit = None if found is None else found[0]
    prob = _Problem(scenario)
    base: dict[str, Any] = dict(config=name, periods=cfg.time.periods,
                                load_scale=cfg.grid.load_scale,
                                voltage_margin_pu=cfg.grid.voltage_margin_pu,
                                model_load_limit=limit)
    try:
        periods = prob.solve(prob.cfg)
    except InfeasibleError as exc:
        return CheckReport(feasible=False, infeasible_periods=(), error=str(exc), **base)
    bad = tuple(p.t0 for p in periods if p.status.value != "optimal")
    scale = cfg.grid.load_scale
    if not bad:
        max_scale, capped = None, False
        if fixes:  # the headroom: the largest load_scale up to 4x the configured one,
            # and short of the load at which the linear model has no operating point
            top = 4.0 * max(scale, 0.25)
            if limit is not None:
                top = min(top, scale + (1.0 - 1e-3) * (limit - scale))
            capped = prob.feasible(prob.variant(load_scale=top))
            max_scale = (top if capped else
                         _bisect(lambda s: prob.feasible(prob.variant(load_scale=s)), scale, top))
        return CheckReport(feasible=True, infeasible_periods=(), max_load_scale=max_scale,
                           max_load_scale_capped=capped, **base)
    report: dict[str, Any] = dict(feasible=False, infeasible_periods=bad,
                                  blocking=_blocking(periods, cfg), **base)
    if fixes:
        ok_scale = lambda s: prob.feasible(prob.variant(load_scale=s))  # noqa: E731
        good = scale / 2  # halve until feasible (zero load need not be: PV, no reverse flow)
        while good > scale * 1e-3 and not ok_scale(good):
            good /= 2
        # None when no scale down to 1/1000 of the configured one helps: the load is not
        # what blocks it (never a suggestion of load_scale <= 0)
        report["max_load_scale"] = (_bisect(ok_scale, good, min(2 * good, scale))
                                    if good > scale * 1e-3 else None)
        report["load_scale_searched"] = True
        ok_dg = lambda d: prob.feasible(prob.variant(dg_extra_mw=d))  # noqa: E731
        total_load = float(np.sum(prob.network.p_load)) * max(scale, 1.0) ** 2
        big = max(1.0, 2.0 * total_load)  # more than the whole feeder's peak load
        if cfg.generators:  # no DG configured: no capacity to add (None: not searched)
            report["dg_missing_mw"] = (_bisect(ok_dg, big, 0.0) if ok_dg(big)
                                       else float("inf"))
        margin = cfg.grid.voltage_margin_pu
        if margin > 0 and prob.feasible(prob.variant(margin=0.0)):
            report["max_voltage_margin_pu"] = _bisect(
                lambda m: prob.feasible(prob.variant(margin=m)), 0.0, margin)
    return CheckReport(**report)
