"""Stage 2 with the regulators and capacitors as they operate (``grid.regulators =
"operate"``; docs/network.md, "Regulators and capacitors as they operate").

:func:`tap_plan` runs the feeder's own RegControls and CapControls over the run's slots
(:func:`~wdrmpc.network.operate`: OpenDSS's static control loop hour by hour on the
forecast: the loads at ``demand_multiplier(t) * grid.load_scale``, the PV units at their
forecast and the stations at their predicted charging, the DGs at zero) and builds one
stage-2 problem per distinct tap set (and capacitor states): its LinDist3Flow is
:meth:`~wdrmpc.network.ControlSchedule.model` at that set, its magnitudes linearised at
the base load of that network (``grid.linearise_at = "flat"``), or one problem per period
at the period's own AC solve (``"operating-point"``: the model exact at the period's
forecast, the magnitudes' tangent at OpenDSS's ``|V|`` there). Period ``t`` is solved on
the problem of its first slot's taps over its whole horizon (the later slots' taps are
the schedule's too, but the LP holds the first slot's); each problem is built once and
updated as every problem is (:class:`~wdrmpc.mpc.Stage2Model`), so a tap set that comes
back reuses its LP warm.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.config import ScenarioConfig
from wdrmpc.data import expand_pv_units
from wdrmpc.errors import ConfigError
from wdrmpc.mpc._phase_view import PhaseView, grid_source
from wdrmpc.network import ControlSchedule, PhaseNetwork, operate

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.mpc._prepare import Prepared
    from wdrmpc.network import Network
    from wdrmpc.tube import Stage1Result

__all__ = ["TapPlan", "control_schedule", "tap_plan"]


@dataclass(frozen=True, eq=False)
class TapPlan:
    """The schedule and one prepared problem per distinct tap set.

    ``schedule`` the :class:`~wdrmpc.network.ControlSchedule` over the run's slots;
    ``slot_set`` ``(H,)`` the problem of each slot; ``problems`` the problems (stage 1
    shared), each at the taps of its first slot ``first_slot``; ``schedule_s`` the time of
    the control loop and ``build_s`` of every problem (offline); ``periods`` the run's."""

    schedule: ControlSchedule
    slot_set: np.ndarray
    first_slot: tuple[int, ...]
    problems: tuple[Prepared, ...]
    schedule_s: float
    build_s: float
    periods: int

    @property
    def period_taps(self) -> np.ndarray:
        """``(Tl, R)`` each period's tap positions."""
        out: np.ndarray = self.schedule.taps[:self.periods]
        return out

    def problem(self, t0: int) -> Prepared:
        """The problem period ``t0`` is solved on."""
        return self.problems[int(self.slot_set[t0])]

    @property
    def tap_operations(self) -> np.ndarray:
        """``(R,)`` steps each regulator moves over the run's periods, ``sum_t |tap_t -
        tap_{t-1}|`` (the first period's move from the base solve's taps not counted)."""
        out: np.ndarray = np.abs(np.diff(self.period_taps, axis=0)).sum(axis=0)
        return out

    @property
    def n_sets(self) -> int:
        """The distinct problems the periods are solved on."""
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


def _source(config: ScenarioConfig, day: ControlSchedule, slot: int) -> PhaseView:
    """The grid at slot ``slot``'s taps and states; at its operating point where the
    config linearises there."""
    net = day.network_at(slot)
    view = grid_source(net, config)
    assert isinstance(view, PhaseView)
    if config.grid.linearise_at == "flat":
        return view
    model = day.model(slot, at_operating_point=True)
    vm = np.asarray(day.ac_vm_pu[slot], dtype=float)
    v_ref = np.where(np.isfinite(vm) & (vm > 0), vm, view.phases.v_ref)
    phases = dataclasses.replace(view.phases, v_ref=v_ref, model=model)
    return dataclasses.replace(view, phases=phases)


def tap_plan(config: ScenarioConfig, network: Network | PhaseNetwork, data: ScenarioData,
             stage1: Stage1Result | None = None) -> TapPlan:
    """The schedule and the problems of ``grid.regulators = "operate"`` (module
    docstring), every problem screened and reformulated as :func:`~wdrmpc.mpc.prepare`
    does, on one stage 1 (``stage1``, or built here).

    Raises
    ------
    ConfigError
        A single-phase network (no regulators to operate), a per-node demand multiplier,
        or an hour OpenDSS did not converge at (its taps are not known).
    """
    from wdrmpc.errors import NetworkError
    from wdrmpc.mpc._prepare import build_spec, feedback_margins, prepare, run_stage1

    if not isinstance(network, PhaseNetwork):
        raise ConfigError(f"grid.regulators = 'operate' runs a three-phase feeder's "
                          f"RegControls; case {config.case!r} is a single-phase network: "
                          "set grid.regulators = 'frozen'")
    t_start = time.perf_counter()
    day = control_schedule(config, network, data)
    schedule_s = time.perf_counter() - t_start
    if stage1 is None:
        stage1 = run_stage1(config, data)
    slots = config.time.periods
    per_period = config.grid.linearise_at != "flat"
    index: dict[tuple[float, ...], int] = {}
    slot_set = np.zeros(day.hours, dtype=np.int64)
    first: list[int] = []
    for t in range(day.hours):
        key = (float(t),) if per_period and t < slots else (
            *day.taps[t].tolist(), *day.capacitor_states[t].tolist())
        if key not in index:
            index[key] = len(first)
            first.append(t)
        slot_set[t] = index[key]
    problems: list[Prepared] = []
    for t in first:
        if t >= slots:  # a set only the look-ahead reaches: no period is solved on it
            problems.append(problems[0])
            continue
        try:
            source = _source(config, day, t)
        except NetworkError as exc:
            raise ConfigError(f"grid.regulators = 'operate': {exc}; set "
                              "grid.regulators = 'frozen'") from exc
        spec = feedback_margins(build_spec(config, network, data, stage1.sets,
                                           source=source), stage1)
        problems.append(prepare(config, network, data, stage1=stage1, spec=spec))
    return TapPlan(schedule=day, slot_set=slot_set, first_slot=tuple(first),
                   problems=tuple(problems), schedule_s=schedule_s,
                   build_s=time.perf_counter() - t_start - schedule_s, periods=slots)
