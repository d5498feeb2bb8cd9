"""Profiles from SimBench: per-node demand and per-unit PV for a year (``data.profile_source``).

SimBench ships, with every grid, a year (2016, 366 days) of 15-minute *relative* profiles:
``net.profiles["load"]`` (columns ``<profile>_pload``/``_qload``, per unit of each load's
``p_mw``/``q_mvar``) and ``net.profiles["renewables"]`` (per unit of each generator's
``p_mw``). Only these relative tables are read; the absolute values
(``simbench.get_absolute_values``, 4.7-9.8 GB for the combined MV/LV grids) are never
built. Rows are treated as evenly spaced (the timestamps are naive CET with DST jumps
but the values ignore DST).

* **Demand** of node ``k`` at a slot: ``sum_l p_mw_l scaling_l prof_l(t)`` over the loads
  merged into node ``k``, averaged over the slot's quarter-hours (hourly by default). The
  result is a per-node multiplier ``(H, n)`` of the Network's ``p_load`` (which is
  ``sum_l p_mw_l scaling_l``); ``q_load`` takes the same multiplier (each node keeps its
  nominal power factor). Slots run on in calendar time from ``profile_date`` and
  ``start_hour``: a horizon past midnight reads the next day's values.
* **PV**: a configured PV unit at bus ``b`` takes the per-unit profile of the PV
  generators that SimBench places at ``b`` (types ``PV*`` and the aggregated LV feeders'
  ``lv_*`` renewable profiles; capacity-weighted when several), times its
  ``rating_mw``. Units with different profiles have distinct, correlated errors;
  units with the same profile have collinear ones. ``data.pv_units = "simbench"``
  configures one unit per node with PV generators (:func:`expand_pv_units`).
* **Samples**: every day of the year whose month is in ``pv_months`` (except the run
  day) gives one sample: the ``H`` slots from ``start_hour`` on, in calendar time. The
  days are split at random into ``n_static`` training days and held-out test days
  (disjoint).
* **Forecast**: the mean of the *same-month* training days per time of day, per unit
  (a climatological day-ahead forecast: it needs no weather model, and same-month
  keeps the season's day length and sun height). The run's forecast is that of
  ``profile_date``'s month. Each sample's error is its day minus the forecast of its
  own month (so the pooled errors are de-seasonalised), clipped to the run's physical
  box ``[-forecast, rating - forecast]``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.data._time import hour_of_day
from wdrmpc.errors import DataError

if TYPE_CHECKING:
    from wdrmpc.config import ScenarioConfig

__all__ = [
    "SIMBENCH_YEAR",
    "SimbenchYear",
    "dispatchable_units",
    "expand_pv_units",
    "pv_sites",
    "simbench_days",
    "simbench_demand_multiplier",
    "simbench_pv_samples",
    "simbench_year",
    "unit_profiles",
]

SIMBENCH_YEAR = 2016
_STEP_H = 0.25
_PV_PREFIXES = ("PV", "lv_")


@dataclass(frozen=True, eq=False)
class SimbenchYear:
    """The relative profiles of one SimBench grid, mapped onto its Network's nodes.

    ``load_p`` / ``load_q``: ``(T, P)`` float32 relative load profiles (T = 35,136
    quarter-hours); ``load_weight_p`` / ``load_weight_q``: ``(P, n)`` MW / MVAr of the
    loads using each profile at each node. ``renewables``: ``(T, U)`` relative
    generator profiles named by ``renewable_names``; ``sgen``: one row per in-service
    generator ``(node bus id, type, profile, p_mw)``.
    """

    code: str
    bus_ids: np.ndarray
    load_p: np.ndarray
    load_q: np.ndarray
    load_weight_p: np.ndarray
    load_weight_q: np.ndarray
    renewables: np.ndarray
    renewable_names: tuple[str, ...]
    sgen: tuple[tuple[int, str, str, float], ...]

    @property
    def n_steps(self) -> int:
        return int(self.load_p.shape[0])

    @property
    def n_days(self) -> int:
        return self.n_steps // 96


def _code_of(case: str) -> str:
    prefix = "simbench:"
    if not case.startswith(prefix):
        raise DataError(f"data.profile_source = 'simbench' needs case = 'simbench:<code>', "
                        f"got case = {case!r}")
    return case[len(prefix):].strip()


@functools.lru_cache(maxsize=2)
def simbench_year(case: str) -> SimbenchYear:
    """Read the relative profiles of ``case = "simbench:<code>"`` (cached, ~30 MB for MV)."""
    from wdrmpc.network import bus_map, load_network, simbench_net

    code = _code_of(case)
    net = simbench_net(code)
    network = load_network(case)
    bmap = bus_map(net)
    node = {int(b): k for k, b in enumerate(network.bus_ids)}
    n = network.n_nodes
    prof = net.profiles
    loads = net.load[net.load["in_service"].astype(bool)]
    names = sorted({str(p) for p in loads["profile"]})
    cols_p: list[str] = []
    cols_q: list[str] = []
    w_p = np.zeros((len(names), n))
    w_q = np.zeros((len(names), n))
    lp = prof["load"]
    for name in names:
        for suffix, cols in (("_pload", cols_p), ("_qload", cols_q)):
            col = name + suffix
            if col not in lp.columns:
                raise DataError(f"SimBench {code}: load profile {col!r} is missing")
            cols.append(col)
    scale = loads["scaling"].to_numpy(dtype=float) if "scaling" in loads else 1.0
    p_mw = loads["p_mw"].to_numpy(dtype=float) * scale
    q_mvar = loads["q_mvar"].to_numpy(dtype=float) * scale
    row_of = {nm: i for i, nm in enumerate(names)}
    for bus, pname, p, q in zip(loads["bus"].to_numpy(dtype=int), loads["profile"],
                                p_mw, q_mvar, strict=True):
        if int(bus) in bmap:
            k = node[bmap[int(bus)]]
            w_p[row_of[str(pname)], k] += p
            w_q[row_of[str(pname)], k] += q
    ren = prof["renewables"]
    ren_names = tuple(c for c in ren.columns if c != "time")
    sgens = net.sgen[net.sgen["in_service"].astype(bool)]
    sgen_rows = tuple(
        (int(bmap[int(b)]), str(t), str(pr), float(p) * float(s))
        for b, t, pr, p, s in zip(sgens["bus"], sgens["type"], sgens["profile"], sgens["p_mw"],
                                  sgens["scaling"], strict=True)
        if int(b) in bmap
    )
    return SimbenchYear(
        code=code,
        bus_ids=np.asarray(network.bus_ids),
        load_p=lp[cols_p].to_numpy(dtype=np.float32),
        load_q=lp[cols_q].to_numpy(dtype=np.float32),
        load_weight_p=w_p,
        load_weight_q=w_q,
        renewables=ren[list(ren_names)].to_numpy(dtype=np.float32),
        renewable_names=ren_names,
        sgen=sgen_rows,
    )


def dispatchable_units(case: str) -> list[tuple[int, str, float]]:
    """The units a DSO can dispatch in a SimBench grid: biomass and hydro generators.

    Returns ``[(node bus id, type, p_mw), ...]``, capacities of merged buses added up.
    """
    year = simbench_year(case)
    out: dict[tuple[int, str], float] = {}
    for bus, typ, _, p in year.sgen:
        if typ.lower().startswith(("biomass", "hydro")):
            out[(bus, typ)] = out.get((bus, typ), 0.0) + p
    return [(b, t, p) for (b, t), p in sorted(out.items())]


def day_index(date: str | None) -> int:
    """Day of the SimBench year (0-based) of ``"YYYY-MM-DD"`` or ``"MM-DD"`` (2016)."""
    import datetime as _dt

    if date is None:
        raise DataError("data.profile_date is required with data.profile_source = 'simbench'")
    text = str(date).strip()
    if len(text) == 5:
        text = f"{SIMBENCH_YEAR}-{text}"
    try:
        d = _dt.date.fromisoformat(text)
    except ValueError as exc:
        raise DataError(f"data.profile_date = {date!r} is not a date 'YYYY-MM-DD'") from exc
    if d.year != SIMBENCH_YEAR:
        raise DataError(f"data.profile_date = {date!r}: SimBench profiles cover "
                        f"{SIMBENCH_YEAR} only")
    return (d - _dt.date(SIMBENCH_YEAR, 1, 1)).days


def _month_of_day(days: np.ndarray) -> np.ndarray:
    base = np.datetime64(f"{SIMBENCH_YEAR}-01-01")
    dates = base + days.astype("timedelta64[D]")
    return dates.astype("datetime64[M]").astype(int) % 12 + 1


def _slot_rows(day: int, n_slots: int, dt_h: float, start_hour: float) -> np.ndarray:
    """``(H, k)`` quarter-hour row indices that each slot averages."""
    per = dt_h / _STEP_H
    k = int(round(per))
    if k < 1 or abs(per - k) > 1e-9:
        raise DataError(f"time.dt_h = {dt_h} h: SimBench profiles have 15-min steps; dt_h "
                        "must be a whole multiple of 0.25 h")
    first = day * 96 + int(round(start_hour / _STEP_H))
    return first + np.arange(n_slots)[:, None] * k + np.arange(k)[None, :]


def simbench_demand_multiplier(
    year: SimbenchYear, *, day: int, n_slots: int, dt_h: float, start_hour: float
) -> np.ndarray:
    """``(H, n)`` per-node multiplier of ``p_load`` (0 at nodes without load)."""
    rows = _slot_rows(day, n_slots, dt_h, start_hour)
    if rows.max() >= year.n_steps:
        raise DataError(f"the run ({n_slots} slots from day {day + 1}) runs past the end of the "
                        f"SimBench year; choose an earlier data.profile_date")
    prof = year.load_p[rows].astype(float).mean(axis=1)  # (H, P)
    p_node = prof @ year.load_weight_p  # (H, n) MW
    nominal = year.load_weight_p.sum(axis=0)
    mult = np.zeros_like(p_node)
    has = nominal > 0
    mult[:, has] = p_node[:, has] / nominal[has]
    return mult


def _pv_mixtures(
    year: SimbenchYear, pv_buses: list[int]
) -> tuple[tuple[tuple[tuple[str, float], ...], ...], np.ndarray]:
    """The distinct per-unit PV profiles of the configured PV buses and each unit's one.

    A bus's profile is the capacity-weighted mix of the SimBench PV generators there
    (``((renewable profile, weight), ...)``, weights summing to 1). Returns the distinct
    mixes (first appearance order) and ``(R,)`` the index of each unit's mix: units with
    the same index have the same per-unit profile, so their errors are collinear.
    """
    col = {nm: i for i, nm in enumerate(year.renewable_names)}
    cap: dict[int, dict[str, float]] = {}
    for b, _, pr, p in year.sgen:
        if pr.startswith(_PV_PREFIXES) and pr in col and p > 0:
            site = cap.setdefault(b, {})
            site[pr] = site.get(pr, 0.0) + p
    mixes: dict[tuple[tuple[str, float], ...], int] = {}
    index = np.zeros(len(pv_buses), dtype=np.int64)
    for r, bus in enumerate(pv_buses):
        units = cap.get(int(bus))
        if not units:
            raise DataError(
                f"pv at bus {bus}: SimBench {year.code} has no PV generator there; buses "
                f"with PV profiles: {sorted(cap)}")
        total = sum(units.values())
        key = tuple((pr, p / total) for pr, p in sorted(units.items()))
        index[r] = mixes.setdefault(key, len(mixes))
    return tuple(mixes), index


def _mix_rows(year: SimbenchYear, mixes: tuple[tuple[tuple[str, float], ...], ...],
              rows: np.ndarray) -> np.ndarray:
    """``rows.shape + (P,)``: the distinct PV profiles at the quarter-hour ``rows``."""
    col = {nm: i for i, nm in enumerate(year.renewable_names)}
    out = np.zeros(rows.shape + (len(mixes),))
    for p, mix in enumerate(mixes):
        for pr, w in mix:
            out[..., p] += year.renewables[rows, col[pr]].astype(float) * w
    return out


def unit_profiles(year: SimbenchYear, pv_buses: list[int]) -> np.ndarray:
    """``(T, R)`` per-unit PV profile of each configured PV bus over the whole year.

    The reference form (``T x R`` floats: 160 MB for the 569 units of
    ``1-MVLV-rural-all-0-sw``); :func:`simbench_pv_samples` reads only the sample days'
    rows of the distinct profiles instead.
    """
    mixes, index = _pv_mixtures(year, pv_buses)
    return _mix_rows(year, mixes, np.arange(year.n_steps))[:, index]


def pv_sites(case: str) -> list[tuple[int, float]]:
    """Every node of a SimBench grid with in-service PV generators, and their capacity.

    The PV generators are those :func:`simbench_pv_samples` takes profiles from (types
    ``PV*``, and the aggregated LV feeders' ``lv_*`` renewables) with ``p_mw > 0``.
    Returns ``[(node bus id, sum of p_mw x scaling MW), ...]`` sorted by bus id.
    """
    year = simbench_year(case)
    names = set(year.renewable_names)
    out: dict[int, float] = {}
    for b, _, pr, p in year.sgen:
        if pr.startswith(_PV_PREFIXES) and pr in names and p > 0:
            out[b] = out.get(b, 0.0) + p
    return sorted(out.items())


def expand_pv_units(config: ScenarioConfig) -> ScenarioConfig:
    """The config with ``data.pv_units = "simbench"`` resolved into its ``[[pv]]`` list.

    One PV unit per node with SimBench PV generators (:func:`pv_sites`), rated at their
    summed ``p_mw x scaling``; the result has ``data.pv_units = "listed"``, so expanding
    twice changes nothing. Any other config is returned as it is.
    """
    import dataclasses

    from wdrmpc.config import PVConfig, PVUnits

    if config.data.pv_units is not PVUnits.SIMBENCH:
        return config
    sites = pv_sites(str(config.case))
    if not sites:
        raise DataError(f"data.pv_units = 'simbench': SimBench {config.case} has no in-service "
                        "PV generator; list the PV units as [[pv]] tables")
    pv = tuple(PVConfig(bus=int(b), rating_mw=float(p)) for b, p in sites)
    return dataclasses.replace(config, pv=pv,
                               data=dataclasses.replace(config.data, pv_units=PVUnits.LISTED))


@dataclass(frozen=True)
class PVSamples:
    """Per-unit PV samples split into training and test days, with the run's forecast.

    ``profile_index`` ``(R,)``: each unit's profile among the distinct ones (units with
    the same index have identical per-unit errors).
    """

    train_pu: np.ndarray  # (N_static, H, R) errors, per unit of rating
    test_pu: np.ndarray  # (N_test, H, R)
    forecast_pu: np.ndarray  # (H, R)
    train_days: np.ndarray
    test_days: np.ndarray
    clipped_fraction: float
    profile_index: np.ndarray  # (R,) int


def simbench_pv_samples(
    year: SimbenchYear,
    *,
    pv_buses: list[int],
    day: int,
    n_slots: int,
    dt_h: float,
    start_hour: float,
    months: tuple[int, ...],
    n_static: int,
    rng: np.random.Generator,
) -> PVSamples:
    """Training/test PV error samples (per unit) and the run day's forecast; see module doc.

    Everything is computed on the distinct profiles (a handful, however many units share
    them) at the sample days' rows only, then spread to the units.
    """
    mixes, index = _pv_mixtures(year, pv_buses)
    rows0 = _slot_rows(0, n_slots, dt_h, start_hour)
    span_days = int(np.ceil((rows0.max() + 1) / 96))
    days = np.arange(year.n_days - span_days + 1)
    month = _month_of_day(days)
    keep = np.isin(month, np.asarray(months)) & (days != day)
    cand = days[keep]
    if n_static >= cand.size:
        raise DataError(f"risk.static_samples = {n_static} needs more days than the "
                        f"{cand.size} SimBench days in months {months} (leave some for test): "
                        "add months to data.pv_months")
    perm = rng.permutation(cand.size)
    train_days = np.sort(cand[perm[:n_static]])
    test_days = np.sort(cand[perm[n_static:]])

    def samples(ds: np.ndarray) -> np.ndarray:
        idx = ds[:, None, None] * 96 + rows0[None]  # (D, H, k)
        return _mix_rows(year, mixes, idx).mean(axis=2)  # (D, H, P)

    train = samples(train_days)
    test = samples(test_days)
    run_month = int(_month_of_day(np.array([day]))[0])
    tm = _month_of_day(train_days)
    fc_of: dict[int, np.ndarray] = {}
    for m in sorted(set(tm.tolist()) | {run_month}):
        sel = tm == m
        if not sel.any():
            raise DataError(f"no training day in month {m} (the run day's month must be in "
                            f"data.pv_months {months}, with enough static samples)")
        fc_of[m] = train[sel].mean(axis=0)
    forecast = fc_of[run_month]

    def errors(x: np.ndarray, ds: np.ndarray) -> np.ndarray:
        ms = _month_of_day(ds)
        fcs = np.stack([fc_of.get(int(m), forecast) for m in ms])
        return x - fcs

    e_train = errors(train, train_days)[..., index]
    # test days of a month without training days use the run month's forecast
    e_test = errors(test, test_days)[..., index]
    forecast = forecast[:, index]
    lo, hi = -forecast, 1.0 - forecast
    clipped = float(np.mean((e_train < lo) | (e_train > hi)))
    return PVSamples(
        train_pu=np.clip(e_train, lo, hi),
        test_pu=np.clip(e_test, lo, hi),
        forecast_pu=forecast,
        train_days=train_days,
        test_days=test_days,
        clipped_fraction=clipped,
        profile_index=index,
    )


def simbench_scenario_parts(
    config: ScenarioConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, PVSamples]:
    """Demand multiplier ``(H, n)``, hour of day, PV rating, forecast and errors (MW).

    ``data.pv_units = "simbench"`` is expanded first (:func:`expand_pv_units`).
    """
    config = expand_pv_units(config)
    case = str(config.case)
    tcfg, dcfg = config.time, config.data
    n_slots = int(tcfg.periods) + int(tcfg.horizon)
    day = day_index(dcfg.profile_date)
    year = simbench_year(case)
    mult = simbench_demand_multiplier(year, day=day, n_slots=n_slots, dt_h=float(tcfg.dt_h),
                                      start_hour=float(tcfg.start_hour))
    rating = np.asarray([float(u.rating_mw) for u in config.pv], dtype=float)
    pv = simbench_pv_samples(
        year, pv_buses=[int(u.bus) for u in config.pv], day=day, n_slots=n_slots,
        dt_h=float(tcfg.dt_h), start_hour=float(tcfg.start_hour),
        months=tuple(int(m) for m in dcfg.pv_months),
        n_static=int(config.risk.static_samples), rng=rng)
    hod = hour_of_day(n_slots, float(tcfg.dt_h), float(tcfg.start_hour))
    return mult, hod, rating, pv.forecast_pu * rating, pv.train_pu * rating, pv


def simbench_days(config: ScenarioConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]:
    """The SimBench year by date for a backtest (``wdrmpc.data.dated_history``).

    Returns ``(dates, pv, profile_index, demand)``: the 366 dates of 2016; ``(D, per_day,
    P)`` the distinct per-unit PV profiles of the configured units (slot means of the
    quarter-hours), ``(R,)`` each unit's profile; ``(D, per_day, n)`` the per-node demand
    multiplier of ``p_load`` (as :func:`simbench_demand_multiplier`, 0 at nodes without
    load). Each day holds only its own quarter-hours (no slot reads the next day).
    """
    config = expand_pv_units(config)
    dt_h = float(config.time.dt_h)
    per = dt_h / _STEP_H
    k = int(round(per))
    if k < 1 or abs(per - k) > 1e-9 or 96 % k:
        raise DataError(f"time.dt_h = {dt_h} h: SimBench profiles have 15-min steps; dt_h "
                        "must be a whole multiple of 0.25 h that divides 24 h")
    year = simbench_year(str(config.case))
    n_days, per_day = year.n_days, 96 // k
    rows = (np.arange(n_days)[:, None, None] * 96 + np.arange(per_day)[None, :, None] * k
            + np.arange(k)[None, None, :])  # (D, per_day, k)
    mixes, index = _pv_mixtures(year, [int(u.bus) for u in config.pv])
    pv = _mix_rows(year, mixes, rows).mean(axis=2)
    prof = year.load_p[rows.reshape(-1)].astype(float).reshape(n_days, per_day, k, -1)
    p_node = prof.mean(axis=2) @ year.load_weight_p  # (D, per_day, n) MW
    nominal = year.load_weight_p.sum(axis=0)
    demand = np.zeros_like(p_node)
    has = nominal > 0
    demand[:, :, has] = p_node[:, :, has] / nominal[has]
    dates = np.arange(np.datetime64(f"{SIMBENCH_YEAR}-01-01", "D"),
                      np.datetime64(f"{SIMBENCH_YEAR}-01-01", "D") + n_days)
    return dates, np.clip(pv, 0.0, 1.0), index, demand
