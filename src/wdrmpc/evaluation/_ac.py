"""AC validation of a closed-loop run: are LinDistFlow-feasible realisations AC-feasible?

The reliability estimator (:mod:`wdrmpc.evaluation._reliability`) judges voltages with
the LinDistFlow model the controller plans with. This module re-solves the same
realised injections with a full AC power flow (power-grid-model, losses included) and
counts how many realisations change verdict.

For each of ``n`` test realisations (a fresh disturbance sequence ``w`` and a held-out
PV error day ``xi``, drawn as :func:`~wdrmpc.evaluation.evaluate` draws them) and each
applied period ``t``:

* active injections: ``realise(loop, w, xi).p_inj`` (loads, DG output after the
  decision rule, PV forecast plus error, station draw after the feedback ``K e``);
* reactive injections: ``-demand_multiplier(t) q_load + Q^G(t)`` (the loop's applied
  DG reactive set-points; the stations and PV units draw no reactive power, as in the
  stage-2 model), identical in every realisation;
* LinDistFlow voltages: ``realise(...).v`` (what the reliability estimator uses);
* AC voltages: power-grid-model batches over the ``n * Tl`` (realisation, period) pairs,
  chunked so that one batch's working memory stays below ``max_chunk_mb`` (the whole
  5,477-node SimBench MV/LV system: about 1,000 flows a batch at the default 512 MiB).

On a three-phase feeder the AC reference is OpenDSS on the feeder's own file, one compiled
circuit re-solved per (realisation, period): :mod:`wdrmpc.evaluation._ac_phase`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from wdrmpc.evaluation._ac_tally import ACTally
from wdrmpc.evaluation._reliability import _test_days, realise
from wdrmpc.families import THERMAL, Readout
from wdrmpc.families import TOL as _TOL

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.network import Network, PhaseNetwork
    from wdrmpc.simulation import ClosedLoop


class RunParts(Protocol):
    """What the AC check reads of a run (:class:`wdrmpc.RunResult` has it)."""

    @property
    def loop(self) -> ClosedLoop: ...
    @property
    def data(self) -> ScenarioData: ...
    @property
    def network(self) -> Network | PhaseNetwork: ...

__all__ = ["ACValidation", "ac_validate", "reactive_injections"]

#: Working memory per node and (realisation, period) power flow of one batch: about a
#: dozen float64 arrays of that size live at once (realised injections and LinDistFlow
#: voltages and their temporaries, power-grid-model's input copies and its output).
_BYTES_PER_NODE_FLOW = 96


@dataclass(frozen=True, eq=False)
class ACValidation:
    """Voltage reliability under AC and under LinDistFlow for the same realisations.

    Attributes
    ----------
    n_scenarios : int
        Test realisations (each spans all ``n_periods`` applied periods).
    n_periods : int
        Applied periods ``Tl``.
    reliability_lin, reliability_ac : float
        Share of realisations with every non-root voltage inside
        ``[v_min, v_max]`` in every period, under LinDistFlow and under AC.
    lin_ok_ac_violated : int
        Realisations feasible under LinDistFlow that violate a voltage limit under AC.
    lin_violated_ac_ok : int
        The reverse.
    max_abs_dv_pu : float
        ``max |V_ac - V_lin|`` over realisations, periods and nodes (p.u.).
    mean_abs_dv_pu : float
        Mean of ``|V_ac - V_lin|`` over the same.
    v_ac_min_pu, v_ac_max_pu, v_lin_min_pu, v_lin_max_pu : float
        Extremes of the non-root voltages.
    max_violation_ac_pu : float
        Largest AC voltage-limit violation (0 if none).
    diverged : int
        Power flows that did not converge (their realisations count as violated).
    ac_s : float
        Wall time of the AC batch (s).
    total_s : float
        Wall time including sampling and preparing injections (s).
    max_loading, max_loading_lin : float, optional
        Grids with rated branches (the ``thermal`` family): the largest apparent power of
        a rated branch over its rating, over realisations, periods and branches, from the
        AC engine's branch results (the larger of the line's ``s_from`` and ``s_to``) and
        from the LinDistFlow flows; on a three-phase feeder the largest current of a
        rated branch phase over its rating (OpenDSS's branch currents) and LinDist3Flow's
        ``|S| / (V_min kV_LN I_max)``; None without ratings (and then not in the summary).
    overloaded_share, overloaded_share_lin : float, optional
        The share of realisations in which some rated branch carries more than its
        rating in some period (by more than ``1e-7`` MVA), under AC and LinDistFlow.
    v_node_min_pu, v_node_max_pu : numpy.ndarray, optional
        ``(Tl, n_nodes)``: the lowest and highest AC voltage of each node in each period
        over the realisations (the root at ``v0``; NaN where every flow diverged). Not
        in :meth:`as_dict` (the summary); the run's ``trajectories.nc`` and voltage
        figure carry them.
    """

    n_scenarios: int
    n_periods: int
    reliability_lin: float
    reliability_ac: float
    lin_ok_ac_violated: int
    lin_violated_ac_ok: int
    max_abs_dv_pu: float
    mean_abs_dv_pu: float
    v_ac_min_pu: float
    v_ac_max_pu: float
    v_lin_min_pu: float
    v_lin_max_pu: float
    max_violation_ac_pu: float
    diverged: int
    ac_s: float
    total_s: float
    max_loading: float | None = None
    max_loading_lin: float | None = None
    overloaded_share: float | None = None
    overloaded_share_lin: float | None = None
    v_node_min_pu: np.ndarray | None = None
    v_node_max_pu: np.ndarray | None = None
    #: three-phase feeders with unbalance limits: ``grid.unbalance``'s measure, the share of
    #: realisations whose every three-phase bus keeps it within the limit in every period
    #: computed from OpenDSS's complex voltages, and its largest value
    unbalance_measure: str | None = None
    unbalance_reliability_ac: float | None = None
    unbalance_max_ac: float | None = None

    @property
    def power_flows_per_s(self) -> float:
        """(Realisation, period) AC power flows per second of the whole validation."""
        return self.n_scenarios * self.n_periods / max(self.total_s, 1e-12)

    @property
    def scenarios_per_s(self) -> float:
        """Whole-run realisations (all periods each) per second."""
        return self.n_scenarios / max(self.total_s, 1e-12)

    def as_dict(self) -> dict[str, float | int | str]:
        """Plain-data form (for JSON)."""
        out: dict[str, float | int | str] = {
            k: getattr(self, k) for k in self.__dataclass_fields__
            if not k.startswith("v_node_") and getattr(self, k) is not None
        }
        out["power_flows_per_s"] = self.power_flows_per_s
        out["scenarios_per_s"] = self.scenarios_per_s
        return out


def reactive_injections(loop: ClosedLoop) -> np.ndarray:
    """Net reactive injections ``(Tl, nodes)`` MVAr of the applied periods.

    ``-demand_multiplier(t) q_load + Q^G(t)`` at the DG nodes; the substation (node 0)
    balances the rest and its entry is left 0.
    """
    spec = loop.spec
    qg = np.asarray(loop.qg, dtype=float)
    tl = qg.shape[0]
    q = -np.asarray(spec.load_q_mvar)[:tl]
    np.add.at(q.T, np.asarray(spec.unit_nodes), qg.T)
    q[:, 0] = 0.0
    return q


class _Loading:
    """The rated branches' loading over the AC check's realisations (the ``thermal``
    family's elements), AC and LinDistFlow; nothing without a rating."""

    def __init__(self, readout: Readout | None, n_total: int) -> None:
        self.readout = readout
        self.over_ac = np.zeros(n_total, dtype=bool)
        self.over_lin = np.zeros(n_total, dtype=bool)
        self.max_ac = self.max_lin = 0.0

    def add(self, at: slice, s_ac: np.ndarray, v_lin: np.ndarray) -> None:
        """A batch: the AC branch flows ``(n, Tl, nodes)`` (MVA, NaN where diverged) and the
        LinDistFlow readings ``(n, Tl, spec nodes)`` of realisations ``at``."""
        ro = self.readout
        assert ro is not None
        n, tl = s_ac.shape[:2]
        beyond_ac = s_ac[:, :, ro.element_node] - ro.limit  # (n, Tl, M)
        rows = v_lin[:, :, ro.nodes].reshape(n * tl, ro.size).T
        measure = THERMAL.measure
        assert measure is not None
        beyond_lin = measure(ro, rows).T.reshape(n, tl, -1)
        self.over_ac[at] = (np.nan_to_num(beyond_ac) > _TOL).any(axis=(1, 2))
        self.over_lin[at] = (beyond_lin > _TOL).any(axis=(1, 2))
        self.max_ac = max(self.max_ac, float(np.nanmax(1.0 + beyond_ac / ro.limit, initial=0.0)))
        self.max_lin = max(self.max_lin, float(np.max(1.0 + beyond_lin / ro.limit, initial=0.0)))

    def fields(self) -> dict[str, Any]:
        """:class:`ACValidation`'s loading fields (none without a rating)."""
        if self.readout is None:
            return {}
        return {"max_loading": self.max_ac, "max_loading_lin": self.max_lin,
                "overloaded_share": float(self.over_ac.mean()),
                "overloaded_share_lin": float(self.over_lin.mean())}


def _parts(result_or_loop: RunParts | ClosedLoop, data: ScenarioData | None,
           network: Network | PhaseNetwork | None
           ) -> tuple[ClosedLoop, ScenarioData, Network | PhaseNetwork]:
    from wdrmpc.simulation import ClosedLoop

    if isinstance(result_or_loop, ClosedLoop):
        loop = result_or_loop
    else:
        loop = result_or_loop.loop
        data = result_or_loop.data if data is None else data
        network = result_or_loop.network if network is None else network
    if data is None or network is None:
        raise TypeError(
            "ac_validate needs the scenario data and the network: pass a RunResult, "
            "or a ClosedLoop with data=... and network=..."
        )
    return loop, data, network


def ac_validate(
    result_or_loop: RunParts | ClosedLoop,
    data: ScenarioData | None = None,
    network: Network | PhaseNetwork | None = None,
    *,
    n_scenarios: int = 10000,
    rng: np.random.Generator | int | None = None,
    chunk_flows: int = 120_000,
    max_chunk_mb: float = 512.0,
    threading: int = 0,
    tolerance: float = 1e-8,
) -> ACValidation:
    """Validate a closed-loop run's voltages with a full AC power flow.

    Parameters
    ----------
    result_or_loop : RunResult or ClosedLoop
        A :class:`wdrmpc.RunResult` (data and network taken from it) or a closed loop.
    data : ScenarioData, optional
        Needed with a bare closed loop: source of disturbances and test PV errors.
    network : Network, optional
        Needed with a bare closed loop: the network the loop was built on.
    n_scenarios : int, optional
        Test realisations (each covers every applied period).
    rng : numpy.random.Generator or int, optional
        Random source (an int seeds a new generator; ``None`` means seed 0).
    chunk_flows : int, optional
        Realisations are drawn in blocks of ``chunk_flows // Tl`` (the random stream, and
        so the result, does not depend on ``max_chunk_mb``), at most this many
        (realisation, period) power flows per power-grid-model batch.
    max_chunk_mb : float, optional
        Bound on the working memory of one batch (MiB, estimated at
        ``_BYTES_PER_NODE_FLOW`` bytes per node and power flow: the injections, their
        copies for power-grid-model, its voltages and the LinDistFlow ones): a block is
        solved in batches of at most ``max_chunk_mb / (nodes * Tl * 96 B)`` realisations.
        512 MiB holds the whole default block (120,000 flows) up to 46 nodes, and about
        1,000 flows at 5,477 nodes.
    threading : int, optional
        power-grid-model threading (0: one thread per core).
    tolerance : float, optional
        AC convergence tolerance on the voltage (p.u.); ``1e-8`` is two orders below
        the violation tolerance ``1e-7`` and about 3x faster than ``1e-10``.

    Returns
    -------
    ACValidation

    Raises
    ------
    TypeError
        A bare loop without ``data`` or ``network``.
    ValueError
        ``n_scenarios`` or ``chunk_flows`` below 1, ``max_chunk_mb`` not positive.

    Examples
    --------
    >>> import wdrmpc
    >>> from wdrmpc.evaluation import ac_validate
    >>> res = wdrmpc.run("paper-38bus", periods=2, tests=100)  # doctest: +SKIP
    >>> ac_validate(res, n_scenarios=1000, rng=1).reliability_ac  # doctest: +SKIP
    1.0
    """
    t_start = time.perf_counter()
    if int(n_scenarios) != n_scenarios or n_scenarios < 1:
        raise ValueError(f"n_scenarios = {n_scenarios!r} must be a whole number >= 1")
    if chunk_flows < 1:
        raise ValueError(f"chunk_flows = {chunk_flows!r} must be >= 1")
    if not max_chunk_mb > 0:
        raise ValueError(f"max_chunk_mb = {max_chunk_mb!r} must be > 0")
    loop, data, network = _parts(result_or_loop, data, network)
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(0 if rng is None else rng)
    if loop.spec.phases is not None:  # a phase grid: OpenDSS (LinDist3Flow's data)
        from wdrmpc.evaluation._ac_phase import phase_ac_validate

        return ACValidation(**phase_ac_validate(loop, data, n_scenarios=int(n_scenarios),
                                                rng=rng, chunk_flows=chunk_flows))
    from wdrmpc.network import Network, ac_power_flow

    if not isinstance(network, Network):
        raise TypeError(f"a single-phase closed loop is checked on its Network, got "
                        f"{type(network).__name__}")
    spec = loop.spec
    tl = int(np.asarray(loop.pg).shape[0])
    n_nodes = int(network.n_nodes)  # the spec's readout rows (branch flows) follow them
    q_t = reactive_injections(loop)[:, :n_nodes]  # (Tl, nodes)
    thermal = _Loading(THERMAL.readout_of(spec), int(n_scenarios))
    v_min, v_max = float(spec.v_min_pu), float(spec.v_max_pu)
    days = getattr(data, "pv_errors_test", None)
    # draws in blocks of chunk_flows // Tl realisations (the random stream does not depend
    # on the memory bound), solved in sub-chunks of at most max_chunk_mb working memory
    per_draw = max(1, chunk_flows // tl)
    per_solve = max(1, int(max_chunk_mb * 2**20) // (_BYTES_PER_NODE_FLOW * n_nodes * tl))
    tally = ACTally(int(n_scenarios), tl, n_nodes - 1)
    ac_s = 0.0
    done = 0
    while done < n_scenarios:
        n_draw = min(per_draw, int(n_scenarios) - done)
        w_all = data.disturbance_model.sample(rng, n_draw)
        if days is None:  # data that only samples: the errors of the whole block
            xi_all = data.sample_pv_errors_test(rng, n_draw)
        else:  # the day of each realisation (= sample_pv_errors_test(rng, n_draw))
            day_of = _test_days(data, rng, n_draw)
        for a in range(0, n_draw, per_solve):
            b = min(n_draw, a + per_solve)
            n = b - a
            xi = xi_all[a:b] if days is None else days[day_of[a:b]]
            real = realise(loop, w_all[a:b], xi)
            p = real.p_inj[:, :, :n_nodes].reshape(n * tl, n_nodes)
            q = np.broadcast_to(q_t, (n, tl, n_nodes)).reshape(n * tl, n_nodes)
            t_ac = time.perf_counter()
            if thermal.readout is None:
                v_flat = ac_power_flow(network, p, q, v0=float(spec.v0_pu),
                                       threading=threading, tolerance=tolerance,
                                       on_divergence="nan")
            else:
                v_flat, s_flat = ac_power_flow(network, p, q, v0=float(spec.v0_pu),
                                               threading=threading, tolerance=tolerance,
                                               on_divergence="nan", branch_flows=True)
                thermal.add(slice(done + a, done + b), s_flat.reshape(n, tl, n_nodes),
                            real.v)
            ac_s += time.perf_counter() - t_ac
            del p, q
            v_ac = v_flat.reshape(n, tl, n_nodes)[:, :, 1:]
            v_lin = real.v[:, :, 1:n_nodes]
            row_nan = np.asarray(np.isnan(v_ac).any(axis=2))  # (n, Tl)
            bad_flow = row_nan.any(axis=1)
            # violations from each flow's extremes (no more (n, Tl, nodes) temporaries); a
            # diverged flow is NaN at every node
            hi_ac, lo_ac = v_ac.max(axis=2), v_ac.min(axis=2)  # (n, Tl)
            over_ac = np.maximum(np.maximum(v_min - lo_ac, hi_ac - v_max), 0.0)
            hi_lin, lo_lin = v_lin.max(axis=2), v_lin.min(axis=2)
            over_lin = np.maximum(np.maximum(v_min - lo_lin, hi_lin - v_max), 0.0)
            ok_ac = ~bad_flow & ~(np.nan_to_num(over_ac) > _TOL).any(axis=1)
            ok_lin = ~(over_lin > _TOL).any(axis=1)
            tally.envelope(v_ac)
            np.subtract(v_ac, v_lin, out=v_ac)  # in place: v_ac is not needed any more
            np.abs(v_ac, out=v_ac)
            tally.add(slice(done + a, done + b), ok_lin=ok_lin, ok_ac=ok_ac,
                      ac=None if row_nan.all() else (lo_ac, hi_ac), lin=(lo_lin, hi_lin),
                      over_ac=over_ac, dv=v_ac, diverged=int(row_nan.sum()))
            del real, v_flat, v_ac, v_lin, xi
        done += n_draw
    return ACValidation(
        **tally.fields(n_nodes - 1, "AC"),
        **thermal.fields(),
        ac_s=ac_s,
        total_s=time.perf_counter() - t_start,
        v_node_min_pu=np.hstack([np.full((tl, 1), float(spec.v0_pu)), tally.node_lo]),
        v_node_max_pu=np.hstack([np.full((tl, 1), float(spec.v0_pu)), tally.node_hi]),
    )
