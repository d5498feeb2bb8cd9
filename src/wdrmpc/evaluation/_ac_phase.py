"""The AC check of a closed-loop run on a three-phase feeder, by OpenDSS.

The single-phase check (:mod:`wdrmpc.evaluation._ac`) batches power-grid-model flows of a
balanced equivalent. On a three-phase feeder the reference is OpenDSS on the feeder's own
file (:class:`wdrmpc.network.DssFlow`): compiled once, its regulators held at the taps of
its base solve (the model's), every device of the scenario one constant-power element per
phase it is on. For each test realisation ``(w, xi)`` and applied period ``t``:

* the file's loads are at ``demand_multiplier(t) * load_scale`` times their nominal kW and
  kvar, as the spec has them (OpenDSS applies each load's own voltage model);
* each device phase node gets the realised device injection of the realisation: the
  spec's net injection ``realise(...).p_inj`` plus the spec's load there, spread over the
  phases (a balanced ``"abc"`` device a third on each); reactive: the loop's DG
  set-points, as in the single-phase check;
* the LinDist3Flow voltages are ``realise(...).v`` at the phase nodes, the ones the
  reliability estimator judges;
* with ``grid.regulators = "operate"`` the regulators and capacitors of each period are
  set to its taps and states of the run's schedule (:attr:`ClosedLoop.taps`) before its
  solves.

Thermal (the ``thermal`` family's rated branch phases, where the run has them): each
solve's current magnitudes (:meth:`~wdrmpc.network.DssFlow.branch_currents`, A) against
the rating the rows stand for, ``I_max = S / (v_min kV_LN)`` (a line's ``normamps``, a
transformer's kVA per phase over ``kV_LN``, after ``thermal_rating_scale``:
:func:`~wdrmpc.families.phase_rating_amps`), reported in the single-phase check's keys:
``max_loading`` the largest ``I / I_max``, ``overloaded_share`` the realisations with some
``I > I_max``, and their LinDist3Flow counterparts from the rows (``|S| / S_max`` on the
circle).

Reliability counts a realisation feasible when every non-source phase node is within
``[v_min, v_max]`` in every period; the per-node envelope covers every spec node: the
grid's own through its readout (balanced nodes the mean of their phases), then the rows
the families declare read from the AC voltages (the unbalance rows' scaled deviation),
so it has the shape of the run's voltages.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.errors import WdrmpcError
from wdrmpc.evaluation._ac import _Loading, reactive_injections
from wdrmpc.evaluation._ac_tally import ACTally
from wdrmpc.evaluation._reliability import _test_days, realise
from wdrmpc.families import THERMAL, Readout
from wdrmpc.families import TOL as _TOL

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.mpc import Stage2Spec
    from wdrmpc.simulation import ClosedLoop

__all__ = ["phase_ac_validate"]

#: Voltages per working array of one chunk of the AC check (16.8 million: 134 MB each).
_CHUNK_VALUES = 2**24


def _device_columns(spec: Stage2Spec) -> tuple[np.ndarray, np.ndarray, Any]:
    """The spec nodes with devices, the phase nodes their power reaches, and the
    ``(phase nodes, device nodes)`` spread between them."""
    dev = np.unique(np.concatenate([spec.unit_nodes, spec.pv_nodes, spec.station_nodes])
                    .astype(np.int64))
    dev = dev[dev > 0]
    assert spec.phases is not None  # a three-phase run's spec
    cols = spec.phases.spread[:, dev].tocsr()
    need = np.unique(cols.nonzero()[0])
    return dev, need, cols[need]


def _load_scales(loop: ClosedLoop, tl: int) -> np.ndarray:
    """``(Tl,)`` factor of the feeder's nominal loads in each period."""
    spec = loop.spec
    dm = np.asarray(spec.demand_multiplier, dtype=float)
    if dm.ndim != 1:
        assert spec.phases is not None  # a three-phase run's spec
        raise WdrmpcError(
            f"the AC check of {spec.phases.network.name!r} scales every load of the feeder by "
            "one factor per period; a per-node demand multiplier is not covered")
    return dm[:tl] * float(loop.config.grid.load_scale)


def _row_readings(readouts: tuple[Readout, ...], base: np.ndarray) -> np.ndarray:
    """``(m, E)`` the declared rows' readings of the AC readings of the grid's nodes
    ``(m, n)``: their part in the voltages; NaN for rows with a part in the injections (the
    LVUR and VUF rows' angles), which has no AC counterpart here (the AC check judges
    their measure from OpenDSS's phasors instead)."""
    if not readouts:
        return np.zeros((base.shape[0], 0))
    out = []
    for r in readouts:
        x = np.asarray(r.v_sens @ base.T).T + r.const
        if r.p_sens.nnz or r.q_sens.nnz:
            x = np.full_like(x, np.nan)
        out.append(x)
    return np.concatenate(out, axis=-1)


def _unbalance_buses(net: Any) -> np.ndarray:
    """``(B, 3)`` the phase nodes of each bus with phases a, b and c (not split-phase, not
    the source): the buses the ``voltage_unbalance`` family limits."""
    out = []
    for pos in range(1, net.n_buses):
        at = np.flatnonzero(net.node_bus == pos)
        if at.size == 3 and not np.any(net.node_half[at]) and net.parent[at[0]] >= 0:
            out.append(at[np.argsort(net.node_phase[at])])  # a, b, c
    return np.asarray(out, dtype=np.int64).reshape(-1, 3)


def _measure_of(name: str) -> Any:
    from wdrmpc.families import lvur, pvur, vuf

    return {"lvur": lvur, "vuf": vuf, "pvur": pvur}[name]


def _current_scale(loop: ClosedLoop, ro: Readout | None) -> np.ndarray | None:
    """``(P,)`` MVA per A of each phase node's branch at ``v_min`` (``v_min kV_LN / 1000``):
    a current times it is in the unit of the thermal rows' limits, so that the loading is
    ``I / I_max`` (None without thermal rows)."""
    if ro is None:
        return None
    ph = loop.spec.phases
    assert ph is not None  # a three-phase run's spec
    net = ph.network
    kv = np.asarray(net.kv_base_ln, dtype=float)[np.asarray(net.node_bus)]
    out: np.ndarray = float(loop.config.grid.v_min_pu) * kv / 1e3
    return out


def _solve_each(flow: Any, p_kw: np.ndarray, q_kvar: np.ndarray, scale: float, *,
                currents: bool, buses: np.ndarray, measure: Any
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Each row of ``p_kw`` (``(S, k)``) solved on its own: ``(S, P)`` magnitudes as
    :meth:`DssFlow.batch` gives them, with ``currents`` the ``(S, P)`` branch currents (A),
    and with ``buses`` the ``(S, B)`` unbalance measure of each from OpenDSS's complex
    voltages of the same solve (NaN where a flow diverged); None for what is not asked."""
    n = p_kw.shape[0]
    v = np.empty((n, flow.network.n_nodes))
    amps = np.empty_like(v) if currents else None
    unb = np.empty((n, buses.shape[0])) if buses.size else None
    for i in range(n):
        v[i] = flow.solve(p_kw[i], q_kvar, scale)
        if amps is not None:
            amps[i] = flow.branch_currents()
        if unb is not None:
            unb[i] = measure(flow.phasors()[buses])
    return v, amps, unb


def phase_ac_validate(
    loop: ClosedLoop, data: ScenarioData, *, n_scenarios: int, rng: np.random.Generator,
    chunk_flows: int = 120_000, tolerance: float = 1e-6,
) -> dict[str, Any]:
    """The fields of :class:`~wdrmpc.evaluation.ACValidation` for a three-phase run
    (module docstring)."""
    from wdrmpc.network import DssFlow

    t_start = time.perf_counter()
    spec = loop.spec
    ph = spec.phases
    if ph is None:
        raise WdrmpcError("the OpenDSS AC check is for three-phase runs; a single-phase run "
                          "takes the power-grid-model check (evaluation.ac_validate)")
    net = ph.network
    tl = int(np.asarray(loop.pg).shape[0])
    n_p = ph.n_phase_nodes
    dev, need, spread = _device_columns(spec)
    scales = _load_scales(loop, tl)
    t_ac = time.perf_counter()
    flow = DssFlow(net, nodes=need, tolerance=tolerance)
    taps = loop.taps
    ac_s = time.perf_counter() - t_ac
    q_dev = (reactive_injections(loop) + spec.load_q_mvar[:tl])[:, dev]  # (Tl, D) MVAr
    q_kvar = np.asarray(spread @ q_dev.T).T * 1e3  # (Tl, k)
    load_p = spec.load_p_mw[:tl, dev]
    judged = np.zeros(n_p, dtype=bool)
    judged[np.asarray(net.dss_node_index)] = True
    judged &= np.asarray(net.parent) >= 0
    spread_dense = spread.toarray()  # (k, D): the devices' power onto their phase nodes
    readout = ph.readout.tocsr()
    grid = spec.grid
    v_min, v_max = float(spec.v_min_pu), float(spec.v_max_pu)
    days = getattr(data, "pv_errors_test", None)
    unb_grid = loop.config.grid
    unb_buses = _unbalance_buses(net) if spec.family_readout("voltage_unbalance") \
        is not None else np.zeros((0, 3), dtype=np.int64)
    unb_measure = _measure_of(str(unb_grid.unbalance))
    unb_ok = np.ones(int(n_scenarios), dtype=bool)
    unb_max = -np.inf
    # realisations per chunk: ``chunk_flows`` power flows, and at most _CHUNK_VALUES
    # voltages per (realisation, period, spec node) array, of which a chunk holds about
    # eight (IEEE 9500: about 116 realisations instead of 1000, 9.4 GiB peak before)
    per_draw = max(1, min(chunk_flows // tl, _CHUNK_VALUES // (tl * spec.n_nodes)))
    n_total = int(n_scenarios)
    tally = ACTally(n_total, tl, spec.n_nodes)
    ro = THERMAL.readout_of(spec)
    thermal = _Loading(ro, n_total)
    mva_per_amp = _current_scale(loop, ro)
    done = 0
    while done < n_total:
        n = min(per_draw, n_total - done)
        w = data.disturbance_model.sample(rng, n)
        xi = data.sample_pv_errors_test(rng, n) if days is None \
            else days[_test_days(data, rng, n)]
        real = realise(loop, w, xi)
        p_dev = real.p_inj[:, :, dev] + load_p[None]  # (n, Tl, D) MW
        p_kw = np.einsum("kd,ntd->ntk", spread_dense, p_dev) * 1e3
        v_ac = np.empty((n, tl, n_p))
        s_ac = None if mva_per_amp is None else np.empty((n, tl, n_p))
        t_ac = time.perf_counter()
        unb_bad = np.zeros(n, dtype=bool)
        for t in range(tl):
            if taps is not None:  # grid.regulators = "operate": the period's taps
                taps.schedule.apply(flow, t)
            want_i = s_ac is not None and mva_per_amp is not None
            if unb_buses.size or want_i:
                v_ac[:, t], amps, u_t = _solve_each(
                    flow, p_kw[:, t], q_kvar[t], scales[t], currents=want_i,
                    buses=unb_buses, measure=unb_measure)
                if amps is not None and s_ac is not None and mva_per_amp is not None:
                    s_ac[:, t] = amps * mva_per_amp
                if u_t is not None:
                    unb_bad |= ~np.all(u_t <= unb_grid.unbalance_max_pu + _TOL, axis=1)
                    if np.isfinite(u_t).any():
                        unb_max = max(unb_max, float(np.nanmax(u_t)))
            else:
                v_ac[:, t] = flow.batch(p_kw[:, t], q_kvar[t], scales[t])
        unb_ok[done:done + n] = ~unb_bad
        ac_s += time.perf_counter() - t_ac
        if s_ac is not None:
            thermal.add(slice(done, done + n), s_ac, real.v)
        v_lin = real.v[:, :, :n_p][:, :, judged]
        bad: np.ndarray = np.any(np.isnan(v_ac[:, :, judged]), axis=2)  # (n, Tl)
        base = (np.asarray(readout @ v_ac.reshape(n * tl, n_p).T).T + ph.offset)
        tally.envelope(np.concatenate([base, _row_readings(grid.readouts, base)],
                                      axis=-1).reshape(n, tl, -1))
        va = v_ac[:, :, judged]
        over_ac = np.maximum(np.maximum(v_min - va, va - v_max), 0.0)
        over_lin = np.maximum(np.maximum(v_min - v_lin, v_lin - v_max), 0.0)
        ac_over = np.any(np.nan_to_num(over_ac) > _TOL, axis=(1, 2))
        tally.add(slice(done, done + n), ok_lin=~np.any(over_lin > _TOL, axis=(1, 2)),
                  ok_ac=~np.any(bad, axis=1) & ~ac_over,
                  ac=None if bad.all() else (va, va), lin=(v_lin, v_lin), over_ac=over_ac,
                  dv=np.abs(va - v_lin), diverged=int(bad.sum()))
        done += n
    return {
        **tally.fields(int(judged.sum()), "OpenDSS"), **thermal.fields(), "ac_s": ac_s,
        "total_s": time.perf_counter() - t_start,
        "v_node_min_pu": tally.node_lo, "v_node_max_pu": tally.node_hi,
        **({} if not unb_buses.size else {
            "unbalance_measure": str(unb_grid.unbalance),
            "unbalance_reliability_ac": float(unb_ok.mean()),
            "unbalance_max_ac": unb_max}),
    }
