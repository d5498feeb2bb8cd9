"""Out-of-sample reliability of a closed-loop run, vectorised over test realisations.

A test realisation is a fresh disturbance sequence ``w`` from the true generator and
a day of PV forecast errors ``xi`` from the held-out test set. Because the nominal
trajectory does not depend on the realisation (FORMULATION section 7), every
realised quantity is an affine function of ``(w, xi)``:

* ``e(t+1) = a_cl e(t) + w(t)``, realised SoC ``z(t+1) + e(t+1)``,
* realised battery power ``v(t) + K e(t)``,
* realised DG output ``P^G_g(t) - alpha_g(t) 1^T xi(t)``,
* realised voltage ``V(t) + M[:, res] xi(t) - M[:, rule] alpha(t) 1^T xi(t) - M[:, st] K e(t)``
  (the feedback ``K e`` changes the station's draw from the grid; the substation
  balances it).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.evaluation._fast import fast_violations, fold_days, fold_violations, voltage_groups
from wdrmpc.evaluation._state import device_limits, slot_state
from wdrmpc.families import TOL, Family, GridView, box_violation, counted_names, present

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.simulation import ClosedLoop

__all__ = [
    "FEW_TEST_DAYS",
    "ElementShare",
    "FewTestDaysWarning",
    "Realisations",
    "Reliability",
    "clean_pairs",
    "evaluate",
    "in_sample_joint",
    "joint_failures",
    "realise",
    "violations",
    "wilson",
]

#: A run whose reliability stands on fewer held-out PV days warns (:class:`FewTestDaysWarning`):
#: its interval is wide (at 19 days and a rate of 1, Wilson's lower end is 0.83)
FEW_TEST_DAYS = 20
_Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


class FewTestDaysWarning(UserWarning):
    """The out-of-sample reliability stands on fewer than :data:`FEW_TEST_DAYS` held-out
    PV days (a backtest's day, judged on itself, expects it)."""


def wilson(rate: float, n: int, z: float = _Z95) -> tuple[float, float]:
    """Wilson's score interval ``(low, high)`` for a share ``rate`` of ``n`` independent
    draws (Wilson 1927; Brown, Cai and DasGupta 2001 recommend it over Wald's, which
    reads ``+/- 0`` at a rate of 0 or 1). ``n = 0``: ``(0, 1)``."""
    if n <= 0:
        return 0.0, 1.0
    p = min(max(float(rate), 0.0), 1.0)
    z2 = z * z / n
    center = (p + z2 / 2.0) / (1.0 + z2)
    half = z / (1.0 + z2) * float(np.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n)))
    # at a share of 0 or 1 that end is the share itself (exactly, not to rounding)
    lo = 0.0 if p == 0.0 else max(center - half, 0.0)
    hi = 1.0 if p == 1.0 else min(center + half, 1.0)
    return float(lo), float(hi)

@dataclass(frozen=True, eq=False)
class Realisations:
    """Realised trajectories of ``n`` test realisations (arrays lead with the test axis)."""

    soc: np.ndarray  # (n, Tl, S): SoC at the end of each slot
    pb: np.ndarray  # (n, Tl, S)
    pg: np.ndarray  # (n, Tl, G)
    v: np.ndarray  # (n, Tl, n_nodes)
    p_inj: np.ndarray  # (n, Tl, n_nodes) realised net active injections (MW)
    p0: np.ndarray  # (n, Tl) realised substation import (MW)
    #: (n, Tl, G) realised lower limit of each generator: a PV curtailment unit cannot
    #: curtail more than the PV unit produces, ``-max(forecast + xi, 0)``
    pg_min: np.ndarray
    #: (n, Tl, G) realised upper limit: a setpoint unit's curtailment ``-pg`` holds its
    #: setpoint only while ``-pg + xi_r >= 0`` (``min(xi_r, 0)``); else the plan's limit
    pg_max: np.ndarray


@dataclass(frozen=True)
class ElementShare:
    """One element of a device family and the share of realisations violating it."""

    element: str  # "station at bus 5", "generator at bus 12", "substation at bus 1"
    share: float


@dataclass(frozen=True, eq=False)
class Reliability:
    """Joint and per-constraint-family reliability (share of tests with no violation).

    ``rates`` maps ``joint`` and each family to the mean over rounds; ``interval95`` to its
    95 % Wilson interval over the independent draws it stands on (``interval_draws``: the
    held-out PV days for the joint and the families of the PV errors, the realisations
    for the others; see :func:`evaluate`); ``ci95`` to the interval's larger side (``rate
    +/- ci95`` covers it); ``max_violation`` to the largest violation seen (in each
    family's unit, :data:`wdrmpc.families.REGISTRY`). ``joint`` counts the families of
    :func:`wdrmpc.families.counted` (the substation only where one of its limits is
    finite).
    """

    rates: dict[str, float]
    ci95: dict[str, float]
    per_round: dict[str, np.ndarray]
    max_violation: dict[str, float]
    n_tests: int
    n_rounds: int
    #: the held-out PV days the test draws resample: the PV families' (and the joint)
    #: independent draws, whatever ``n_tests`` (0 where unknown)
    n_test_days: int = 0
    #: per family and ``joint``: the share of realisations violating it in each applied
    #: slot (the SoC at the slot's end), ``(Tl,)`` each
    per_slot: dict[str, np.ndarray] | None = None
    #: per device family (and per family measuring elements, a branch): the share of
    #: realisations in which each element (a station, a branch, a
    #: DG, a PV unit's curtailment, the substation) is violated in some slot
    per_element: dict[str, tuple[ElementShare, ...]] | None = None
    #: per family and ``joint``: the 95 % Wilson interval ``(low, high)`` of its rate
    interval95: dict[str, tuple[float, float]] | None = None
    #: per family and ``joint``: the independent draws its interval counts
    interval_draws: dict[str, int] | None = None
    #: the few-test-days warning (:data:`FEW_TEST_DAYS`), None where there were enough
    warning: str | None = None

    @property
    def n_pairs(self) -> int:
        """The (test day, EV disturbance sequence) pairs judged: tests x rounds."""
        return self.n_tests * self.n_rounds

    def as_dict(self) -> dict[str, object]:
        """Plain-data form for ``summary.json``."""
        out: dict[str, object] = {
            **{k: float(v) for k, v in self.rates.items()},
            "ci95": {k: float(v) for k, v in self.ci95.items()},
            "max_violation": {k: float(v) for k, v in self.max_violation.items()},
            "n_tests": self.n_tests,
            "n_rounds": self.n_rounds,
            "n_test_days": self.n_test_days,
            "n_pairs": self.n_pairs,
        }
        if self.interval95 is not None:
            out["interval95"] = {k: [float(lo), float(hi)]
                                 for k, (lo, hi) in self.interval95.items()}
        if self.interval_draws is not None:
            out["interval_draws"] = {k: int(v) for k, v in self.interval_draws.items()}
        if self.warning is not None:
            out["warning"] = self.warning
        if self.per_slot is not None:
            out["violated_per_slot"] = {k: [float(x) for x in v]
                                        for k, v in self.per_slot.items()}
        if self.per_element is not None:
            out["violated_per_element"] = {
                k: [{"element": e.element, "share": e.share} for e in v]
                for k, v in self.per_element.items()}
        return out


def realise(loop: ClosedLoop, w: np.ndarray, xi: np.ndarray) -> Realisations:
    """Realised trajectories under disturbances ``w`` (n, >=Tl, S) and PV errors ``xi``.

    ``xi`` has shape (n, >=Tl, R); arrays are cut to the run's Tl periods.
    """
    spec = loop.spec
    stage1 = loop.stage1
    pg, alpha, v_nom = loop.pg, loop.alpha, loop.v
    pb_nom, soc_nom = loop.pb, loop.soc
    tl = pg.shape[0]
    w = np.asarray(w, dtype=float)[:, :tl]
    own = np.asarray(xi, dtype=float)[:, :tl]
    xi = spec.network_errors(own)  # a setpoint unit's error stays at the unit
    n = w.shape[0]
    a_cl = np.asarray(stage1.a_cl)
    gain = np.asarray(stage1.gain)
    e = np.zeros((n, tl + 1, w.shape[2]))
    for t in range(tl):
        e[:, t + 1] = a_cl * e[:, t] + w[:, t]
    soc = soc_nom[None, 1:] + e[:, 1:]
    fb = gain * e[:, :-1]  # K e(t), (n, Tl, S)
    pb = pb_nom[None] + fb
    s = xi.sum(axis=2)  # (n, Tl)
    pg_real = pg[None] - alpha[None, :, : pg.shape[1]] * s[:, :, None]
    # one BLAS product per term over the units' columns: (n Tl, units) @ (units, nodes)
    def times(x: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        flat = np.ascontiguousarray(x).reshape(n * tl, x.shape[-1])
        out: np.ndarray = (flat @ spec.sensitivity_to(nodes).T).reshape(n, tl, -1)
        return out

    v = times(xi, spec.pv_nodes)
    v -= times(s[:, :, None] * alpha[None], spec.rule_nodes)
    if spec.station_nodes.size:
        v -= times(fb, spec.station_nodes)
    v += v_nom[None]
    p_inj = _injections(loop, xi, fb, alpha, s)
    p0 = loop.p0[None] - (1.0 - alpha[None, :, : pg.shape[1]].sum(axis=2)) * s + fb.sum(axis=2)
    lo = np.broadcast_to(spec.unit_limits()[0][:tl], pg_real.shape).copy()
    cut = spec.curtail_pv
    if cut.size:
        lo[:, :, spec.n_dg:] = -np.maximum(spec.pv_forecast_mw[None, :tl, cut] + xi[:, :, cut],
                                           0.0)
    hi = np.broadcast_to(spec.unit_limits()[1][:tl], pg_real.shape).copy()
    if spec.firm_pv.size:
        hi[:, :, spec.firm_units] = np.minimum(own[:, :, spec.firm_pv], 0.0)
    return Realisations(soc=soc, pb=pb, pg=pg_real, v=v, p_inj=p_inj, p0=p0, pg_min=lo,
                        pg_max=hi)


def _injections(
    loop: ClosedLoop, xi: np.ndarray, fb: np.ndarray, alpha: np.ndarray, s: np.ndarray
) -> np.ndarray:
    spec = loop.spec
    pg, pb = loop.pg, loop.pb
    tl = pg.shape[0]
    n = xi.shape[0]
    base = -spec.load_p_mw[:tl]  # (Tl, nodes)
    np.add.at(base.T, spec.unit_nodes, pg.T)
    np.add.at(base.T, spec.pv_nodes, spec.pv_forecast_mw[:tl].T)
    np.subtract.at(base.T, spec.station_nodes, (spec.ev_demand_pred_mw[:tl] + pb).T)
    out = np.broadcast_to(base, (n, *base.shape)).copy()
    out[:, :, spec.pv_nodes] += xi
    g = spec.unit_nodes.size
    out[:, :, spec.unit_nodes] -= alpha[None, :, :g] * s[:, :, None]
    out[:, :, spec.station_nodes] -= fb
    return out


def violations(loop: ClosedLoop, real: Realisations) -> dict[str, np.ndarray]:
    """Largest violation per test and family over the run (0 where none), shape (n,):
    every family of :func:`wdrmpc.families.present`, measured as it declares."""
    spec = loop.spec
    fams = present(spec)
    n, tl = real.pg.shape[:2]
    out = {f.name: np.zeros(n) for f in fams}
    limits = device_limits(loop)
    for t in range(tl):
        state = slot_state(limits, soc=real.soc[:, t].T, pb=real.pb[:, t].T,
                           pg=real.pg[:, t].T, pg_lo=real.pg_min[:, t].T,
                           pg_hi=real.pg_max[:, t].T, p0=real.p0[:, t])
        for f in fams:
            if not f.network:
                np.maximum(out[f.name], f.slot_violation(state), out=out[f.name])
    for f in fams:
        if not f.network:
            continue
        ro = f.readout_of(spec)
        if f.measure is not None and ro is not None:  # the family's measure, per element
            v = real.v[:, :, ro.nodes].reshape(n * tl, ro.size).T
            amount = f.measure(ro, v).reshape(-1, n, tl)
            out[f.name] = np.maximum(amount.max(axis=(0, 2), initial=0.0), 0.0)
            continue
        # every (slot, node) of its readouts an element, realisations last
        v = real.v[:, :, f.nodes(spec)].reshape(n, -1).T
        out[f.name] = box_violation(v, spec.v_min_pu, spec.v_max_pu) / f.scale(spec)
    return out


def _test_days(data: ScenarioData, rng: np.random.Generator, n: int) -> np.ndarray:
    """The test-day index of each of ``n`` realisations, drawn exactly as
    :meth:`~wdrmpc.data.ScenarioData.sample_pv_errors_test` draws them (same stream:
    ``sample_pv_errors_test(rng, n) == pv_errors_test[_test_days(rng, n)]``, tested), so
    that :func:`evaluate` never materialises the ``(n, H, R)`` errors."""
    out: np.ndarray = rng.integers(0, np.asarray(data.pv_errors_test).shape[0], size=int(n))
    return out


def evaluate(
    loop: ClosedLoop,
    data: ScenarioData,
    *,
    tests: int = 5000,
    rounds: int = 50,
    rng: np.random.Generator,
    chunk: int = 25000,
) -> Reliability:
    """Out-of-sample reliability in ``rounds`` x ``tests`` realisations (default 50 x 5000,
    as the paper).

    Each realisation pairs a fresh EV disturbance sequence from the true generator with
    one of the held-out PV test days, drawn with replacement; the rate is the share of
    pairs with no violation. The pairs are not independent draws: pairs that share a day
    share its PV errors. The interval therefore counts the unit that is independent. For
    the joint rate and the families of the PV errors (:attr:`~wdrmpc.families.Family.
    reads_pv_days`) that is the day. Given the ``D`` test days, each of the ``N`` pairs
    fails independently with the days' mean rate ``rbar`` (a day drawn at random, then its
    failure), so the rate's variance over the draw of the days and of the pairs is
    ``Var(r_d) (1 - 1/N) / D + r (1 - r) / N`` (``r_d`` the rate on day ``d``, ``r`` its
    mean), at most ``r (1 - r) / n`` with ``n = N D / (N + D - 1)`` (``Var(r_d) <= r (1 -
    r)``, reached by days that hold or fail whole): a share of ``n`` independent draws,
    ``n <= min(D, N)``. So the 95 % interval is Wilson's score interval for ``n`` (rounded
    down) draws, which treats the share as a binomial one of ``n``: an approximate 95 %
    interval (its coverage is near 95 %, not guaranteed; Brown, Cai and DasGupta 2001), at
    one day and a rate of 1 ``[0.21, 1]``, never ``+/- 0``. A family of the EV
    disturbances alone (SoC, charging power) has ``N`` independent pairs. With several
    rounds the interval widens to the rounds' own spread (``1.96`` standard errors of
    their mean) where that is wider. The intervals assume the test days independent draws
    of the days the plan meets.

    Fewer than :data:`FEW_TEST_DAYS` test days warn (:class:`FewTestDaysWarning`),
    naming the settings that give more within the PV history the data hold (its days are
    the training days plus the test days).
    """
    in_joint = counted_names(loop.spec)
    # the PV errors of a test are one of the held-out days: fold and group once, on them
    tl = loop.pg.shape[0]
    days = np.asarray(data.pv_errors_test, dtype=float)[:, :tl]
    fold = fold_days(loop.spec.network_errors(days))
    groups = voltage_groups(loop, fold)
    fams = present(loop.spec)
    per_round: dict[str, list[float]] = {k: [] for k in ("joint", *(f.name for f in fams))}
    worst = {f.name: 0.0 for f in fams}
    per_slot = {k: np.zeros(tl, dtype=np.int64) for k in per_round}
    # counted per element: the device families, and the network ones measuring elements
    devices = [f for f in fams if f.units is not None or f.measure is not None]
    per_element = {f.name: np.zeros(f.element_nodes(loop.spec).size, dtype=np.int64)
                   for f in devices}
    for _ in range(rounds):
        ok = {k: 0 for k in per_round}
        done = 0
        while done < tests:
            n = min(chunk, tests - done)
            w = data.disturbance_model.sample(rng, n)
            day_of = _test_days(data, rng, n)
            viol = fold_violations(loop, w, days, day_of, fold, groups, 16384, per_slot,
                                   per_element)
            joint = np.zeros(n, dtype=bool)
            for k, amount in viol.items():
                bad = amount > TOL
                ok[k] += int(n - bad.sum())
                if k in in_joint:
                    joint |= bad
                worst[k] = max(worst[k], float(amount.max(initial=0.0)))
            ok["joint"] += int(n - joint.sum())
            done += n
        for k in per_round:
            per_round[k].append(ok[k] / tests)
    arrays = {k: np.array(v) for k, v in per_round.items()}
    rates = {k: float(v.mean()) for k, v in arrays.items()}
    n_days = int(np.asarray(data.pv_errors_test).shape[0])
    n_total = tests * rounds
    pv_days = {f.name for f in fams if f.reads_pv_days}
    by_day = _day_draws(n_total, n_days)
    draws = {f.name: by_day if f.name in pv_days else n_total for f in fams}
    # joint fails where any family it counts fails: it stands on the days where one of them
    # reads the PV errors
    draws["joint"] = by_day if pv_days & set(in_joint) else n_total
    interval: dict[str, tuple[float, float]] = {}
    for k, r in rates.items():
        lo, hi = wilson(r, draws[k])
        if rounds > 1:  # the rounds' own spread where it is wider
            spread = float(_Z95 * arrays[k].std(ddof=1) / np.sqrt(rounds))
            lo, hi = max(min(lo, r - spread), 0.0), min(max(hi, r + spread), 1.0)
        interval[k] = (lo, hi)
    ci = {k: max(rates[k] - lo, hi - rates[k]) for k, (lo, hi) in interval.items()}
    warning = _few_days_warning(data, n_days)
    if warning is not None:
        warnings.warn(warning, FewTestDaysWarning, stacklevel=2)
    return Reliability(rates=rates, ci95=ci, per_round=arrays, max_violation=worst,
                       n_tests=tests, n_rounds=rounds, n_test_days=n_days,
                       interval95=interval, interval_draws=draws, warning=warning,
                       per_slot={k: v / n_total for k, v in per_slot.items()},
                       per_element={f.name: _element_shares(loop, f, per_element[f.name],
                                                            n_total) for f in devices})


def _day_draws(n_pairs: int, n_days: int) -> int:
    """The independent draws a rate of ``n_pairs`` pairs over ``n_days`` resampled days is
    worth at most: ``floor(N D / (N + D - 1))`` (:func:`evaluate`), ``<= min(N, D)``."""
    if n_pairs <= 0 or n_days <= 0:
        return 0
    return int(n_pairs * n_days // (n_pairs + n_days - 1))


def _few_days_warning(data: ScenarioData, n_days: int) -> str | None:
    """The warning of a reliability on fewer than :data:`FEW_TEST_DAYS` test days, with
    the settings that raise the count within the PV history the data hold (None: enough)."""
    if n_days >= FEW_TEST_DAYS:
        return None
    n_train = int(np.asarray(data.pv_errors_train).shape[0])
    history = n_train + n_days
    most = history - FEW_TEST_DAYS  # training days that leave FEW_TEST_DAYS for test
    fix = (f"more months of PV history (data.pv_months, --pv-months; it holds {history} "
           "days)" if most < 1 else
           f"at most {most} training days (risk.static_samples, --static-samples; now "
           f"{n_train}, the PV history holds {history} days; fewer training days also leave "
           "the joint target's calibration fewer days, which can force the box), or more "
           "months of PV history (data.pv_months, --pv-months)")
    return (f"the out-of-sample reliability stands on {n_days} held-out PV test "
            f"day{'s' if n_days != 1 else ''} (fewer than {FEW_TEST_DAYS}): its 95 % interval "
            f"is wide (summary.json: reliability.interval95); {fix} give more")


def _element_shares(loop: ClosedLoop, fam: Family, counts: np.ndarray, n: int
                    ) -> tuple[ElementShare, ...]:
    """Each element of ``fam`` by its bus, with its share of violating realisations."""
    nodes = fam.element_nodes(loop.spec)
    words = _element_words(fam, loop.spec, nodes.size)
    return tuple(ElementShare(element=f"{w} {loop.spec.bus_label(int(k))}",
                              share=float(c) / n)
                 for w, k, c in zip(words, nodes, counts, strict=True))


def _element_words(fam: Family, spec: GridView, m: int) -> list[str]:
    """What each of a family's ``m`` elements is, before its bus: the words of its first
    row where its rows have them (``"phase a of the branch to bus"``), else the family's."""
    ro = fam.readout_of(spec)
    if ro is None or not ro.rows.words or fam.units is not None:
        return [fam.element] * m
    first = np.unique(np.asarray(ro.element), return_index=True)[1]
    return [ro.rows.words[int(i)] for i in first]


def joint_failures(loop: ClosedLoop, w: np.ndarray, xi: np.ndarray, *,
                   day_of: np.ndarray | None = None) -> np.ndarray:
    """``(n,)`` whether each realisation violates any limit counted in ``joint``
    (:func:`fast_violations`, same arguments)."""
    viol = fast_violations(loop, w, xi, day_of=day_of)
    bad = np.zeros(np.asarray(w).shape[0], dtype=bool)
    for k in counted_names(loop.spec):
        bad |= viol[k] > TOL
    return bad


def clean_pairs(loop: ClosedLoop, xi_days: np.ndarray, w: np.ndarray) -> tuple[int, int]:
    """(pairs with no joint violation, pairs) over every (day, sequence) pair."""
    n_d, n_w = xi_days.shape[0], w.shape[0]
    # pair i has day i // n_w: the days are passed once, not repeated per sequence
    bad = joint_failures(loop, np.tile(w, (n_d, 1, 1)), xi_days,
                         day_of=np.repeat(np.arange(n_d), n_w))
    return int((~bad).sum()), int(bad.size)


def in_sample_joint(loop: ClosedLoop, data: ScenarioData, max_sequences: int = 500) -> float:
    """Joint reliability of the plan on its own training data (every day x sequence)."""
    w = np.asarray(data.disturbances_train)[:max_sequences]
    ok, n = clean_pairs(loop, np.asarray(data.pv_errors_train), w)
    return ok / n
