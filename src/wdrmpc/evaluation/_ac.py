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
* AC voltages: one power-grid-model batch over all ``n * Tl`` (realisation, period)
  pairs (chunked to bound memory).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from wdrmpc.errors import WdrmpcError
from wdrmpc.evaluation._reliability import realise

__all__ = ["ACValidation", "ac_validate", "reactive_injections"]

_TOL = 1e-7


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

    @property
    def power_flows_per_s(self) -> float:
        """(Realisation, period) AC power flows per second of the whole validation."""
        return self.n_scenarios * self.n_periods / max(self.total_s, 1e-12)

    @property
    def scenarios_per_s(self) -> float:
        """Whole-run realisations (all periods each) per second."""
        return self.n_scenarios / max(self.total_s, 1e-12)

    def as_dict(self) -> dict[str, float | int]:
        """Plain-data form (for JSON)."""
        out: dict[str, float | int] = {
            k: getattr(self, k) for k in self.__dataclass_fields__
        }
        out["power_flows_per_s"] = self.power_flows_per_s
        out["scenarios_per_s"] = self.scenarios_per_s
        return out


def reactive_injections(loop: Any) -> np.ndarray:
    """Net reactive injections ``(Tl, nodes)`` MVAr of the applied periods.

    ``-demand_multiplier(t) q_load + Q^G(t)`` at the DG nodes; the substation (node 0)
    balances the rest and its entry is left 0.
    """
    spec = loop.spec
    qg = np.asarray(loop.qg, dtype=float)
    tl = qg.shape[0]
    q = -np.asarray(spec.load_q_mvar)[:tl]
    np.add.at(q.T, np.asarray(spec.gen_nodes), qg.T)
    q[:, 0] = 0.0
    return q


def _parts(result_or_loop: Any, data: Any, network: Any) -> tuple[Any, Any, Any]:
    if hasattr(result_or_loop, "loop"):
        loop = result_or_loop.loop
        data = result_or_loop.data if data is None else data
        network = result_or_loop.network if network is None else network
    else:
        loop = result_or_loop
    if data is None or network is None:
        raise TypeError(
            "ac_validate needs the scenario data and the network: pass a RunResult, "
            "or a ClosedLoop with data=... and network=..."
        )
    return loop, data, network


def ac_validate(
    result_or_loop: Any,
    data: Any = None,
    network: Any = None,
    *,
    n_scenarios: int = 10000,
    rng: np.random.Generator | int | None = None,
    chunk_flows: int = 120_000,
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
        At most this many (realisation, period) power flows per power-grid-model batch.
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
        ``n_scenarios`` or ``chunk_flows`` below 1.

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
    loop, data, network = _parts(result_or_loop, data, network)
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(0 if rng is None else rng)
    from wdrmpc.network import ac_power_flow

    spec = loop.spec
    tl = int(np.asarray(loop.pg).shape[0])
    n_nodes = int(network.n_nodes)
    q_t = reactive_injections(loop)  # (Tl, nodes)
    v_min, v_max = float(spec.v_min_pu), float(spec.v_max_pu)
    per_chunk = max(1, chunk_flows // tl)
    ok_lin = np.empty(int(n_scenarios), dtype=bool)
    ok_ac = np.empty(int(n_scenarios), dtype=bool)
    stats = {"dv_max": 0.0, "dv_sum": 0.0, "ac_min": np.inf, "ac_max": -np.inf,
             "lin_min": np.inf, "lin_max": -np.inf, "viol": 0.0}
    diverged = 0
    ac_s = 0.0
    done = 0
    while done < n_scenarios:
        n = min(per_chunk, int(n_scenarios) - done)
        w = data.disturbance_model.sample(rng, n)
        xi = data.sample_pv_errors_test(rng, n)
        real = realise(loop, w, xi)
        p = real.p_inj.reshape(n * tl, n_nodes)
        q = np.broadcast_to(q_t, (n, tl, n_nodes)).reshape(n * tl, n_nodes)
        t_ac = time.perf_counter()
        v_flat = ac_power_flow(network, p, q, v0=float(spec.v0_pu), threading=threading,
                               tolerance=tolerance, on_divergence="nan")
        v_ac = v_flat.reshape(n, tl, n_nodes)[:, :, 1:]
        ac_s += time.perf_counter() - t_ac
        v_lin = real.v[:, :, 1:]
        bad_flow = np.isnan(v_ac).any(axis=(1, 2))
        diverged += int(np.isnan(v_ac).any(axis=2).sum())
        over_ac = np.maximum(np.maximum(v_min - v_ac, v_ac - v_max), 0.0)
        over_lin = np.maximum(np.maximum(v_min - v_lin, v_lin - v_max), 0.0)
        ok_ac[done:done + n] = ~bad_flow & ~(np.nan_to_num(over_ac) > _TOL).any(axis=(1, 2))
        ok_lin[done:done + n] = ~(over_lin > _TOL).any(axis=(1, 2))
        dv = np.abs(v_ac - v_lin)
        stats["dv_max"] = max(stats["dv_max"], float(np.nanmax(dv, initial=0.0)))
        stats["dv_sum"] += float(np.nansum(dv))
        stats["ac_min"] = min(stats["ac_min"], float(np.nanmin(v_ac)))
        stats["ac_max"] = max(stats["ac_max"], float(np.nanmax(v_ac)))
        stats["lin_min"] = min(stats["lin_min"], float(v_lin.min()))
        stats["lin_max"] = max(stats["lin_max"], float(v_lin.max()))
        stats["viol"] = max(stats["viol"], float(np.nanmax(over_ac, initial=0.0)))
        done += n
    if not np.isfinite(stats["ac_min"]):
        raise WdrmpcError("every AC power flow diverged; the realised loading is infeasible")
    n_total = int(n_scenarios)
    return ACValidation(
        n_scenarios=n_total,
        n_periods=tl,
        reliability_lin=float(ok_lin.mean()),
        reliability_ac=float(ok_ac.mean()),
        lin_ok_ac_violated=int((ok_lin & ~ok_ac).sum()),
        lin_violated_ac_ok=int((~ok_lin & ok_ac).sum()),
        max_abs_dv_pu=stats["dv_max"],
        mean_abs_dv_pu=stats["dv_sum"] / (n_total * tl * (n_nodes - 1)),
        v_ac_min_pu=stats["ac_min"],
        v_ac_max_pu=stats["ac_max"],
        v_lin_min_pu=stats["lin_min"],
        v_lin_max_pu=stats["lin_max"],
        max_violation_ac_pu=stats["viol"],
        diverged=diverged,
        ac_s=ac_s,
        total_s=time.perf_counter() - t_start,
    )
