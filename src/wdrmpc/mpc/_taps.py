"""Stage 2 with the regulators and capacitors as they operate (``grid.regulators =
"operate"``; docs/network.md, "Regulators and capacitors as they operate").

:func:`tap_plan` runs the feeder's own RegControls and CapControls over the run's slots
(:func:`~wdrmpc.network.operate`: OpenDSS's static control loop hour by hour on the
forecast: the loads at ``demand_multiplier(t) * grid.load_scale``, the PV units at their
forecast and the stations at their predicted charging, the DGs at zero) and builds one
stage-2 spec per distinct tap set (and capacitor states), its LinDist3Flow
:meth:`~wdrmpc.network.ControlSchedule.model` at that set, linearised at balanced 1 p.u.
phasors (``grid.linearise_at = "flat"``); or one per slot at the slot's own AC solve
(``"operating-point"``: the model exact at the slot's forecast, the magnitudes' tangent
at OpenDSS's ``|V|`` there). The one LP (:class:`~wdrmpc.mpc.Stage2Model`, built once and
updated each period) gives each slot's voltage rows its own spec's sensitivities and
constant voltages (``slot_specs``): a block the ring moves to a slot of another tap set
has its voltage-row coefficients changed, one where the set repeats keeps them. The DR
margins, the bounds and the costs stay the first slot's spec's.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

from wdrmpc.config import LineariseAt, ScenarioConfig
from wdrmpc.data import expand_pv_units
from wdrmpc.errors import ConfigError
from wdrmpc.mpc._phase_view import PhaseView, grid_source
from wdrmpc.network import ControlSchedule, PhaseNetwork, operate

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.mpc._prepare import Prepared
    from wdrmpc.mpc._spec import Stage2Spec
    from wdrmpc.network import Network
    from wdrmpc.tube import Stage1Result

__all__ = ["TapPlan", "control_schedule", "tap_plan"]


@dataclass(frozen=True, eq=False)
class TapPlan:
    """The schedule and the one problem whose slots stand on their taps' grids.

    ``schedule`` the :class:`~wdrmpc.network.ControlSchedule` over the run's slots;
    ``slot_set`` ``(H,)`` the tap set (with the capacitors' states) of each slot;
    ``prepared`` the problem (stage 1, the first slot's spec with the voltage rows any
    set's screen keeps, the DR unit on it, and the model with each slot's grid,
    :class:`~wdrmpc.mpc.Stage2Model`'s ``slot_specs``); ``schedule_s`` the time of the
    control loop and ``build_s`` of the rest (offline); ``periods`` the run's."""

    schedule: ControlSchedule
    slot_set: np.ndarray
    prepared: Prepared
    schedule_s: float
    build_s: float
    periods: int

    @property
    def period_taps(self) -> np.ndarray:
        """``(Tl, R)`` each period's tap positions."""
        out: np.ndarray = self.schedule.taps[:self.periods]
        return out

    @property
    def tap_operations(self) -> np.ndarray:
        """``(R,)`` steps each regulator moves over the run's periods, ``sum_t |tap_t -
        tap_{t-1}|`` (the first period's move from the base solve's taps not counted)."""
        out: np.ndarray = np.abs(np.diff(self.period_taps, axis=0)).sum(axis=0)
        return out

    @property
    def n_sets(self) -> int:
        """The distinct tap sets (and capacitor states) of the periods."""
        return int(np.unique(self.slot_set[:self.periods]).size)


def _device_forecast(view: PhaseView, config: ScenarioConfig, data: ScenarioData
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The phase nodes the devices' forecast reaches and its active power there (kW,
    ``(H, k)``): the PV units at their forecast, the stations drawing their predicted
    charging, the DGs at zero (their dispatch is the plan's)."""
    ph = view.phases
    n = view.n_base
    pv = np.asarray(data.pv_forecast_mw, dtype=float)
    ev = np.asarray(data.ev_demand_pred_mw, dtype=float)
    p = np.zeros((n, pv.shape[0]))  # node-major: np.add.at over the devices' nodes
    np.add.at(p, view.device_nodes(config.pv), pv.T)
    if config.stations:
        np.add.at(p, view.device_nodes(config.stations), -ev[:, :len(config.stations)].T)
    p = p.T
    phase = np.asarray(ph.spread @ p.T).T  # (H, P) MW
    nodes = np.flatnonzero(np.any(phase != 0.0, axis=0))
    return nodes, phase[:, nodes] * 1e3


def control_schedule(config: ScenarioConfig, network: PhaseNetwork, data: ScenarioData
                     ) -> ControlSchedule:
    """OpenDSS's controls over the run's slots on their forecast (module docstring).

    Raises
    ------
    ConfigError
        A per-node demand multiplier (the feeder's loads follow one factor per slot here).
    """
    config = expand_pv_units(config)
    dm = np.asarray(data.demand_multiplier, dtype=float)
    if dm.ndim != 1:
        raise ConfigError(
            f"grid.regulators = 'operate' scales every load of {network.name!r} by one factor "
            "per slot; this scenario's demand multiplier is per node: set "
            "grid.regulators = 'frozen'")
    view = grid_source(network, config)
    assert isinstance(view, PhaseView)
    nodes, p_kw = _device_forecast(view, config, data)
    return operate(network, dm * float(config.grid.load_scale), nodes=nodes,
                   p_kw=p_kw[:dm.size])


def _source(config: ScenarioConfig, day: ControlSchedule, slot: int, *, at_point: bool
            ) -> PhaseView:
    """The grid at slot ``slot``'s taps and states; at its operating point with
    ``at_point``."""
    net = day.network_at(slot)
    view = grid_source(net, config)
    assert isinstance(view, PhaseView)
    if not at_point:
        return view
    model = day.model(slot, at_operating_point=True)
    vm = np.asarray(day.ac_vm_pu[slot], dtype=float)
    v_ref = np.where(np.isfinite(vm) & (vm > 0), vm, view.phases.v_ref)
    phases = dataclasses.replace(view.phases, v_ref=v_ref, model=model)
    return dataclasses.replace(view, phases=phases)


def _merged_rows(specs: list[Stage2Spec], slot_set: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The voltage rows any set's screen keeps, and per slot the sides its own set's
    screen keeps of them (a row another set keeps is free in this set's slots)."""
    rows = np.unique(np.concatenate([s.row_nodes for s in specs]))
    h = specs[0].n_slots
    sides = np.zeros((h, 2, rows.size), dtype=bool)
    for k, s in enumerate(specs):
        own = (np.ones((h, 2, s.row_nodes.size), dtype=bool) if s.voltage_sides is None
               else np.asarray(s.voltage_sides, dtype=bool))
        at = np.searchsorted(rows, s.row_nodes)
        slots = slot_set[:h] == k
        sides[np.ix_(np.flatnonzero(slots), np.arange(2), at)] = own[slots]
    return rows, sides


def tap_plan(config: ScenarioConfig, network: Network | PhaseNetwork, data: ScenarioData,
             stage1: Stage1Result | None = None) -> TapPlan:
    """The schedule and the problem of ``grid.regulators = "operate"`` (module
    docstring), on one stage 1 (``stage1``, or built here).

    Each tap set's spec (at its first slot's taps, the import kept clear of the battery
    feedback) is screened as :func:`~wdrmpc.mpc.prepare` screens one; the problem keeps
    the rows any of them keeps, and its DR unit stands on the first slot's spec.

    Raises
    ------
    ConfigError
        A single-phase network (no regulators to operate), a per-node demand multiplier,
        or an hour OpenDSS did not converge at (its taps are not known).
    """
    from wdrmpc.errors import NetworkError
    from wdrmpc.mpc._model import Stage2Model
    from wdrmpc.mpc._prepare import (
        Prepared,
        build_dr,
        build_spec,
        feedback_margins,
        run_stage1,
        select_voltage_rows,
    )

    if not network.operable_controls:
        raise ConfigError(f"grid.regulators = 'operate' runs a three-phase feeder's "
                          f"RegControls; case {config.case!r} is a single-phase network: "
                          "set grid.regulators = 'frozen'")
    feeder = cast("PhaseNetwork", network)  # the networks with operable controls
    t_start = time.perf_counter()
    day = control_schedule(config, feeder, data)
    schedule_s = time.perf_counter() - t_start
    t_s1 = time.perf_counter()
    if stage1 is None:
        stage1 = run_stage1(config, data)
    stage1_s = time.perf_counter() - t_s1
    index: dict[tuple[float, ...], int] = {}
    slot_set = np.zeros(day.hours, dtype=np.int64)
    first: list[int] = []
    for t in range(day.hours):
        key = (*day.taps[t].tolist(), *day.capacitor_states[t].tolist())
        if key not in index:
            index[key] = len(first)
            first.append(t)
        slot_set[t] = index[key]

    def spec_at(slot: int, *, at_point: bool) -> Stage2Spec:
        try:
            source = _source(config, day, slot, at_point=at_point)
        except NetworkError as exc:
            raise ConfigError(f"grid.regulators = 'operate': {exc}; set "
                              "grid.regulators = 'frozen'") from exc
        return feedback_margins(build_spec(config, network, data, stage1.sets,
                                           source=source), stage1)

    at_point = config.grid.linearise_at is not LineariseAt.FLAT
    sets = [select_voltage_rows(config, spec_at(t, at_point=at_point), data) for t in first]
    rows, sides = _merged_rows(sets, slot_set)

    def keep(spec: Stage2Spec) -> Stage2Spec:
        return dataclasses.replace(spec, voltage_rows=rows, voltage_sides=sides)

    n_slots = sets[0].n_slots
    if at_point:  # every slot at its own operating point (its set's screen)
        slot_specs = [keep(sets[0] if t == 0 else spec_at(t, at_point=True))
                      for t in range(n_slots)]
    else:
        per_set = [keep(s) for s in sets]
        slot_specs = [per_set[int(slot_set[t])] for t in range(n_slots)]
    base = slot_specs[0]
    t_pre = time.perf_counter()
    dr = build_dr(config, base, data)
    model = Stage2Model(base, dr, time_limit_s=config.solver.time_limit_s,
                        slot_specs=slot_specs)
    build_s = time.perf_counter() - t_start - schedule_s
    prepared = Prepared(stage1=stage1, spec=base, model=model, stage1_s=stage1_s,
                        precompute_s=time.perf_counter() - t_pre,
                        offline_s=time.perf_counter() - t_start)
    return TapPlan(schedule=day, slot_set=slot_set, prepared=prepared,
                   schedule_s=schedule_s, build_s=build_s, periods=config.time.periods)
