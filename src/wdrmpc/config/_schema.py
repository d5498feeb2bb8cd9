"""Typed, frozen scenario configuration.

A :class:`ScenarioConfig` is a value: every section is a frozen dataclass validated
in ``__post_init__``. TOML files map one-to-one onto the sections; unknown keys are
an error naming the key and the section, never silently ignored.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

from wdrmpc.config._checks import _check, _finite, _int, _parse_choices
from wdrmpc.config._choices import (
    PHASES,
    Allocation,
    EVModel,
    Formulation,
    JointRows,
    LineariseAt,
    Method,
    ProfileSource,
    PVControl,
    PVUnits,
    Reformulation,
    Regulators,
    Target,
    TubeMode,
    Unbalance,
    VoltageRows,
)
from wdrmpc.config._risk import RiskConfig
from wdrmpc.config._unbalance import check_unbalance, unbalance_limit, unbalance_margin
from wdrmpc.errors import ConfigError

__all__ = [
    "DataConfig",
    "bus_key",
    "DegradationConfig",
    "GeneratorConfig",
    "GridConfig",
    "PVConfig",
    "RiskConfig",
    "ScenarioConfig",
    "SolverConfig",
    "StationConfig",
    "TimeConfig",
]


def _phase(device: Any, where: str) -> None:  # case-insensitive ("A" is "a"), kept lower
    value = device.phase
    _check(isinstance(value, str) and value.lower() in PHASES,
           f"{where}: phase = {value!r} must be one of {', '.join(PHASES)}")
    object.__setattr__(device, "phase", value.lower())


def bus_key(name: str) -> int | str:
    """A bus as a device names it: an OpenDSS bus name that is a whole number is that
    number, any other name its lower case."""
    name = name.strip().lower()
    return int(name) if name.isdigit() else name


def _bus(item: Any, section: str) -> None:
    """A device's bus: a case bus number (an integer >= 0), or on a three-phase feeder the
    bus's OpenDSS name (a string, case-insensitive), stored as :func:`bus_key`."""
    value = item.bus
    if isinstance(value, str):
        _check(bool(value.strip()) and not any(c.isspace() or c == "."
                                               for c in value.strip()),
               f"{section}.bus = {value!r}: a bus name is one word without '.' (the OpenDSS "
               "bus name, without a phase suffix; the phase goes in 'phase')")
        object.__setattr__(item, "bus", bus_key(value))
        return
    _int(value, f"{section}.bus", 0)


@dataclass(frozen=True, kw_only=True)
class TimeConfig:
    """Time settings.

    Attributes
    ----------
    dt_h : slot length in hours.
    horizon : MPC horizon Tc (slots).
    periods : number of receding-horizon periods Tl (slots applied).
    start_hour : hour of day of the first period (0-23).
    """

    dt_h: float = 1.0
    horizon: int = 12
    periods: int = 12
    start_hour: int = 0

    def __post_init__(self) -> None:
        _finite(self.dt_h, "time.dt_h")
        _check(self.dt_h > 0, f"time.dt_h = {self.dt_h} must be > 0 hours")
        _int(self.horizon, "time.horizon", 1)
        _int(self.periods, "time.periods", 1)
        _int(self.start_hour, "time.start_hour", 0)
        _check(self.start_hour < 24, f"time.start_hour = {self.start_hour} must be in 0..23")

    @property
    def n_slots(self) -> int:
        """Slots of data the run needs: every period looks ``horizon`` slots ahead."""
        return self.periods + self.horizon


@dataclass(frozen=True, kw_only=True)
class GridConfig:
    """Network-wide settings."""

    v_min_pu: float = 0.95
    v_max_pu: float = 1.05
    v0_pu: float = 1.0
    voltage_margin_pu: float = 0.0
    load_scale: float = 1.0
    substation_cost_per_mwh: float = 60.0
    substation_p_min_mw: float = -1.0e3
    substation_p_max_mw: float = 1.0e3
    substation_in_decision_rule: bool = False
    #: whether the PV units' curtailment is used at all (each unit's ``curtailable`` then
    #: says whether it can be curtailed); false: no PV unit is curtailed
    pv_curtailment: bool = True
    #: three-phase feeders: the unbalance measure of the ``voltage_unbalance`` family, a
    #: DR-CVaR family like the voltage limits (docs/network.md, "Voltage unbalance"):
    #: ``"lvur"`` (ANSI C84.1 / NEMA MG1, line-to-line), ``"vuf"`` (IEC 61000-4-30 /
    #: EN 50160, ``|V2| / |V1|``) or ``"pvur"`` (phase magnitudes); unused on one phase
    unbalance: Unbalance = Unbalance.LVUR
    #: its limit (a share: 0.03 is 3 %); left out, the measure's standard's
    #: (:data:`~wdrmpc.config.UNBALANCE_DEFAULT_MAX`: LVUR 0.03, VUF 0.02, PVUR 0.02)
    voltage_unbalance_max_pu: float | None = None
    #: what the LVUR and VUF rows keep inside the limit for the model's error against
    #: AC (a share); left out, 0.005 (docs/network.md). PVUR keeps the voltage margin in
    #: proportion and takes none.
    unbalance_margin_pu: float | None = None
    #: the branch thermal limits (docs/network.md, "Thermal ratings"): whether the rated
    #: branches get rows at all (false: the ``thermal`` family is absent), every branch
    #: rating times ``thermal_rating_scale``, and the rating (MVA; a third per phase on a
    #: three-phase feeder) of the branches the source leaves unrated (unset: no row)
    thermal: bool = True
    thermal_rating_scale: float = 1.0
    thermal_default_mva: float | None = None
    #: three-phase feeders (docs/network.md, "Regulators and capacitors as they operate"):
    #: "frozen" holds the regulators and capacitors at the base solve's taps and states;
    #: "operate" runs OpenDSS's own controls hour by hour on the forecast and plans each
    #: period at its hour's taps; ``linearise_at`` "flat" (balanced 1 p.u. phasors) or
    #: "operating-point" (each period's own AC solve; with "operate" only)
    regulators: Regulators = Regulators.FROZEN
    linearise_at: LineariseAt = LineariseAt.FLAT

    @property
    def unbalance_max_pu(self) -> float:
        """The unbalance limit of :attr:`unbalance`: the setting, or its standard's."""
        return unbalance_limit(self)

    @property
    def unbalance_row_margin_pu(self) -> float:
        """What the LVUR and VUF rows keep inside the limit (the setting, or 0.005)."""
        return unbalance_margin(self)

    def __post_init__(self) -> None:
        _parse_choices(self, "grid", {"regulators": Regulators, "linearise_at": LineariseAt})
        _check(self.linearise_at is LineariseAt.FLAT or self.regulators is Regulators.OPERATE,
               "grid.linearise_at = 'operating-point' linearises at each period's solve with "
               "the controls acting; set grid.regulators = 'operate' too")
        for name in ("substation_in_decision_rule", "pv_curtailment", "thermal"):
            _check(isinstance(getattr(self, name), bool),
                   f"grid.{name} = {getattr(self, name)!r} must be true or false")
        check_unbalance(self)
        _finite(self.thermal_rating_scale, "grid.thermal_rating_scale")
        _check(self.thermal_rating_scale > 0,
               f"grid.thermal_rating_scale = {self.thermal_rating_scale} must be > 0")
        if self.thermal_default_mva is not None:
            _finite(self.thermal_default_mva, "grid.thermal_default_mva")
            _check(self.thermal_default_mva > 0, f"grid.thermal_default_mva = "
                   f"{self.thermal_default_mva} must be > 0 MVA (or left out: no row)")
        for name in ("v_min_pu", "v_max_pu", "v0_pu", "voltage_margin_pu", "load_scale",
                     "substation_cost_per_mwh",
                     "substation_p_min_mw", "substation_p_max_mw"):
            _finite(getattr(self, name), f"grid.{name}")
        _check(0 < self.v_min_pu < self.v_max_pu,
               f"grid.v_min_pu = {self.v_min_pu} must be positive and below grid.v_max_pu = "
               f"{self.v_max_pu}")
        _check(self.v_min_pu <= self.v0_pu <= self.v_max_pu,
               f"grid.v0_pu = {self.v0_pu} must lie within [v_min_pu, v_max_pu]")
        _check(self.load_scale >= 0, f"grid.load_scale = {self.load_scale} must be >= 0")
        _check(0 <= 2 * self.voltage_margin_pu < self.v_max_pu - self.v_min_pu,
               f"grid.voltage_margin_pu = {self.voltage_margin_pu} must be >= 0 and leave a "
               "non-empty voltage band")
        _check(self.substation_p_min_mw <= self.substation_p_max_mw,
               "grid.substation_p_min_mw must be <= grid.substation_p_max_mw")


@dataclass(frozen=True, kw_only=True)
class GeneratorConfig:
    """A controllable distributed generator (DG) at a case bus."""

    bus: int | str
    p_min_mw: float = 0.0
    p_max_mw: float = 0.75
    q_min_mvar: float = -0.5
    q_max_mvar: float = 0.5
    cost_per_mwh: float = 30.0
    #: three-phase feeders: the phase it is connected to, or "abc" (balanced, a third on
    #: each phase); single-phase networks take "abc" only
    phase: str = "abc"

    def __post_init__(self) -> None:
        _bus(self, "generators")
        _phase(self, f"generator at bus {self.bus}")
        for name in ("p_min_mw", "p_max_mw", "q_min_mvar", "q_max_mvar", "cost_per_mwh"):
            _finite(getattr(self, name), f"generator at bus {self.bus}: {name}")
        _check(self.p_min_mw <= self.p_max_mw,
               f"generator at bus {self.bus}: p_min_mw = {self.p_min_mw} > p_max_mw = "
               f"{self.p_max_mw}")
        _check(self.q_min_mvar <= self.q_max_mvar,
               f"generator at bus {self.bus}: q_min_mvar > q_max_mvar")


#: How a curtailable PV unit answers its forecast error (:attr:`PVConfig.control`).
PV_CONTROLS = tuple(c.value for c in PVControl)


@dataclass(frozen=True, kw_only=True)
class PVConfig:
    """A PV unit whose forecast error is static uncertainty."""

    bus: int | str
    rating_mw: float = 0.3
    #: whether the unit's active power can be limited (grid-code curtailment): in the plan
    #: and, under the joint target, as a share of the real-time response to a PV error
    curtailable: bool = True
    #: what a curtailed MWh costs (the compensation the operator pays the unit's owner)
    curtailment_cost_per_mwh: float = 50.0
    #: how a curtailable unit answers its own forecast error: "share" (a share of the
    #: decision rule, like a DG) or "setpoint" (a firm active-power setpoint below its
    #: worst-case output: the unit's error stays at the unit, at the price of curtailing
    #: that margin; for a unit the plan must curtail to zero)
    control: PVControl = PVControl.SHARE
    #: three-phase feeders: the phase it feeds, or "abc" (balanced); single-phase: "abc"
    phase: str = "abc"

    def __post_init__(self) -> None:
        _bus(self, "pv")
        _check(self.control in PV_CONTROLS,
               f"pv at bus {self.bus}: control = {str(self.control)!r} must be one of "
               f"{', '.join(repr(c) for c in PV_CONTROLS)}")
        object.__setattr__(self, "control", PVControl(self.control))
        _check(self.control is PVControl.SHARE or self.curtailable is True,
               f"pv at bus {self.bus}: control = 'setpoint' limits the unit's output, so it "
               "needs curtailable = true (or drop control)")
        _phase(self, f"pv at bus {self.bus}")
        _finite(self.rating_mw, f"pv at bus {self.bus}: rating_mw")
        _check(self.rating_mw > 0,
               f"pv at bus {self.bus}: rating_mw = {self.rating_mw} must be > 0")
        _check(isinstance(self.curtailable, bool),
               f"pv at bus {self.bus}: curtailable = {self.curtailable!r} must be true or false")
        _finite(self.curtailment_cost_per_mwh, f"pv at bus {self.bus}: curtailment_cost_per_mwh")
        _check(self.curtailment_cost_per_mwh >= 0,
               f"pv at bus {self.bus}: curtailment_cost_per_mwh = "
               f"{self.curtailment_cost_per_mwh} must be >= 0")


@dataclass(frozen=True, kw_only=True)
class StationConfig:
    """A charging station with a battery; its charging-demand error is dynamic uncertainty."""

    bus: int | str
    capacity_mwh: float = 0.3
    soc_min_mwh: float = 0.0
    soc_init_mwh: float = 0.15
    p_charge_max_mw: float = 0.1
    p_discharge_max_mw: float = 0.1
    demand_peak_mw: float = 0.1
    battery_cost_per_kwh: float = 150.0
    eta_end: float = 0.8
    gain: float | None = None
    #: three-phase feeders: the phase it draws from, or "abc" (balanced); single-phase: "abc"
    phase: str = "abc"

    def __post_init__(self) -> None:
        _bus(self, "stations")
        where = f"station at bus {self.bus}"
        _phase(self, where)
        for name in ("capacity_mwh", "soc_min_mwh", "soc_init_mwh", "p_charge_max_mw",
                     "p_discharge_max_mw", "demand_peak_mw", "battery_cost_per_kwh", "eta_end"):
            _finite(getattr(self, name), f"{where}: {name}")
        _check(self.capacity_mwh > 0, f"{where}: capacity_mwh must be > 0")
        _check(0 <= self.soc_min_mwh < self.capacity_mwh,
               f"{where}: soc_min_mwh = {self.soc_min_mwh} must be in [0, capacity_mwh)")
        _check(self.soc_min_mwh <= self.soc_init_mwh <= self.capacity_mwh,
               f"{where}: soc_init_mwh = {self.soc_init_mwh} must be within [soc_min_mwh, "
               f"capacity_mwh] = [{self.soc_min_mwh}, {self.capacity_mwh}]")
        _check(self.p_charge_max_mw >= 0 and self.p_discharge_max_mw >= 0,
               f"{where}: charge/discharge limits must be >= 0")
        _check(self.demand_peak_mw >= 0, f"{where}: demand_peak_mw must be >= 0")
        _check(self.battery_cost_per_kwh >= 0, f"{where}: battery_cost_per_kwh must be >= 0")
        _check(0 <= self.eta_end < 1,
               f"{where}: eta_end = {self.eta_end} (remaining capacity at end of life) must be "
               "in [0, 1)")
        if self.gain is not None:
            _finite(self.gain, f"{where}: gain")


@dataclass(frozen=True, kw_only=True)
class DegradationConfig:
    """Battery cycle-ageing model T = B1 exp(B2 I_c) sum |P^B| dt (Antoniadou-Plytaria 2020).

    The paper gives no values. Defaults (assumptions, see docs/formulation.md):
    ``b1 * exp(b2 * i_c)`` is the fraction of capacity lost per MWh of throughput
    (unit 1/MWh). With b1 = 6.8e-5, b2 = 0.2, i_c = 1 (C-rate) it is 8.3e-5 per MWh:
    a 0.3 MWh battery reaches 80 % of its capacity after about 4,000 full cycles
    (2,400 MWh of throughput), so throughput costs C^B / (1 - eta_end) x 8.3e-5
    = 18.7 $/MWh for the paper's 150 $/kWh x 0.3 MWh battery.
    """

    b1: float = 6.8e-5
    b2: float = 0.2
    i_c: float = 1.0

    def __post_init__(self) -> None:
        for name in ("b1", "b2", "i_c"):
            _finite(getattr(self, name), f"degradation.{name}")
        _check(self.b1 >= 0, "degradation.b1 must be >= 0")


@dataclass(frozen=True, kw_only=True)
class DataConfig:
    """Where each series comes from: ``"builtin"`` or a CSV/Parquet path."""

    demand: str = "builtin"
    price: str = "builtin"
    pv_weather: str = "723170TYA.CSV"
    pv_months: tuple[int, ...] = (6, 7, 8)
    pv_csv: str | None = None
    ev_csv: str | None = None
    ev_model: EVModel = EVModel.UNIFORM
    ev_radius: float = 0.2
    # "simbench": per-node demand and per-unit PV from the SimBench grid of
    # case = "simbench:<code>" on profile_date (docs/data.md)
    profile_source: ProfileSource = ProfileSource.BUILTIN
    profile_date: str | None = None
    # "listed": the [[pv]] tables; "simbench": one PV unit per node with SimBench PV
    # generators, rated at their p_mw x scaling (expanded in the data stage)
    pv_units: PVUnits = PVUnits.LISTED

    def __post_init__(self) -> None:
        _parse_choices(self, "data", {"profile_source": ProfileSource, "pv_units": PVUnits,
                                      "ev_model": EVModel})
        _check(self.pv_units is not PVUnits.SIMBENCH
               or self.profile_source is ProfileSource.SIMBENCH,
               "data.pv_units = 'simbench' takes the PV units and their profiles from the "
               "SimBench grid: set data.profile_source = 'simbench' (and data.profile_date), "
               "or list the PV units as [[pv]] tables")
        _check(self.profile_source == "builtin" or isinstance(self.profile_date, str),
               "data.profile_date ('YYYY-MM-DD' in 2016) is required with "
               "data.profile_source = 'simbench'")
        object.__setattr__(self, "pv_months", tuple(self.pv_months))
        _check(len(self.pv_months) > 0, "data.pv_months must not be empty")
        for m in self.pv_months:
            _check(isinstance(m, int) and 1 <= m <= 12,
                   f"data.pv_months: {m!r} is not a month 1-12")
        _finite(self.ev_radius, "data.ev_radius")
        _check(0 <= self.ev_radius < 1, f"data.ev_radius = {self.ev_radius} must be in [0, 1)")


@dataclass(frozen=True, kw_only=True)
class SolverConfig:
    """Optimisation settings."""

    formulation: Formulation = Formulation.PROJECTED
    projection_tol: float = 1e-4
    time_limit_s: float = 600.0
    tube_reformulation: Reformulation = Reformulation.EXACT
    dr_reformulation: Reformulation = Reformulation.LIPSCHITZ
    tube_mode: TubeMode = TubeMode.ABSOLUTE
    soft_penalty_per_unit: float = 1.0e5
    #: "screened": voltage rows only where a limit can bind (exact, docs/performance.md,
    #: "Thousands of nodes"); "all": a row pair at every non-root node (the full model).
    voltage_rows: VoltageRows = VoltageRows.SCREENED
    #: the joint target's candidate LPs: "shared" (one LP for every candidate, rows at
    #: every node the error's support can reach, a grid of levels; warm updates) or
    #: "per-candidate" (each candidate's plan has the per-row projected rows at its
    #: level and radius, screened at them; an LP per candidate and fold: for large grids)
    joint_rows: JointRows = JointRows.SHARED

    def __post_init__(self) -> None:
        _parse_choices(self, "solver", {
            "formulation": Formulation, "tube_mode": TubeMode,
            "tube_reformulation": Reformulation, "dr_reformulation": Reformulation,
            "voltage_rows": VoltageRows, "joint_rows": JointRows})
        _finite(self.projection_tol, "solver.projection_tol")
        _check(self.projection_tol > 0, "solver.projection_tol must be > 0")
        _finite(self.time_limit_s, "solver.time_limit_s")
        _check(self.time_limit_s > 0, "solver.time_limit_s must be > 0")
        _finite(self.soft_penalty_per_unit, "solver.soft_penalty_per_unit")


@dataclass(frozen=True, kw_only=True)
class ScenarioConfig:
    """A complete scenario: network, devices on case bus numbers, time, risk, data, solver."""

    name: str = "custom"
    case: str = "case38si"
    seed: int = 0
    method: Method = Method.WDR_MPC
    time: TimeConfig = field(default_factory=TimeConfig)
    grid: GridConfig = field(default_factory=GridConfig)
    generators: tuple[GeneratorConfig, ...] = ()
    pv: tuple[PVConfig, ...] = ()
    stations: tuple[StationConfig, ...] = ()
    degradation: DegradationConfig = field(default_factory=DegradationConfig)
    risk: RiskConfig = field(default_factory=RiskConfig)
    data: DataConfig = field(default_factory=DataConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)

    def __post_init__(self) -> None:
        _parse_choices(self, "", {"method": Method})
        _int(self.seed, "seed", 0)
        _check(self.seed < 2**63, f"seed = {self.seed} must be below 2**63 = {2**63} (it is "
               "stored as a 64-bit integer in trajectories.nc)")
        dt = self.time.dt_h
        for st in self.stations:  # the tube's error dynamics 1 + dt K must be stable
            _check(st.gain is None or abs(1.0 + dt * st.gain) < 1.0,
                   f"station at bus {st.bus}: gain = {st.gain} does not stabilise the SoC "
                   f"error dynamics (|1 + time.dt_h * gain| = {abs(1.0 + dt * (st.gain or 0)):g}"
                   f" >= 1); with time.dt_h = {dt:g} h it must lie in ({-2.0 / dt:g}, 0), "
                   f"{-1.0 / dt:g} is deadbeat; or leave it out to have it designed")
        if self.risk.auto_epsilon:
            _check(self.risk.static_samples >= 2,
                   f"risk.static_samples = {self.risk.static_samples}: risk.epsilon = 'auto' "
                   "chooses the radius by cross-validation over the training days and needs "
                   "at least 2 (--static-samples 2), or give a radius (--epsilon 0.001)")
        for name in ("generators", "pv", "stations"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        _check(self.grid.regulators == "frozen" or self.risk.target is not Target.JOINT
               or self.method is Method.DETERMINISTIC,
               "grid.regulators = 'operate' plans each period at its own taps, which the "
               "joint target's calibration does not do yet; set risk.target = 'individual' "
               "(--target individual) or grid.regulators = 'frozen'")
        _check(len(self.generators) > 0 or self.grid.substation_in_decision_rule,
               "generators: at least one generator is needed to absorb PV forecast errors "
               "(or set grid.substation_in_decision_rule = true)")
        if self.data.pv_units is PVUnits.SIMBENCH:
            _check(self.case.startswith("simbench:"),
                   f"data.pv_units = 'simbench' needs a SimBench grid, case = 'simbench:<code>'; "
                   f"got case = {self.case!r}: list its PV units as [[pv]] tables instead")
            _check(not self.pv,
                   f"data.pv_units = 'simbench' puts one PV unit at every SimBench PV site; "
                   f"remove the {len(self.pv)} [[pv]] table(s) or set data.pv_units = 'listed'")
        for name in ("generators", "pv", "stations"):
            buses = [item.bus for item in getattr(self, name)]
            dup = sorted({b for b in buses if buses.count(b) > 1})
            _check(not dup, f"{name}: more than one entry at bus {dup}; merge them into one")
        firm = [p.bus for p in self.pv if p.control == "setpoint"]
        _check(not firm or self.grid.pv_curtailment,
               f"pv at bus {firm[0] if firm else ''}: control = 'setpoint' limits the unit's "
               "output, but grid.pv_curtailment = false turns every limit off: set "
               "grid.pv_curtailment = true or drop control")
        if self.risk.target is Target.JOINT and self.risk.allocation in (
                Allocation.ITERATIVE, Allocation.BONFERRONI):
            _check(self.method is Method.WDR_MPC
                   and self.solver.formulation is Formulation.PROJECTED,
                   f"risk.allocation = {self.risk.allocation!r} (the union bound) is "
                   f"implemented for wdr-mpc with the projected formulation; method "
                   f"{self.method.value} with formulation {self.solver.formulation.value} runs "
                   "under the joint target with risk.allocation = 'conformal' (the default)")

    def validate_against(self, bus_ids: Iterable[int], root_bus: int,
                         bus_names: Sequence[str] | None = None) -> None:
        """Check every device bus exists in the network and no device sits on the root.

        ``bus_names`` (a three-phase feeder's OpenDSS bus names, the source bus first) let
        a device name its bus; without them a bus is a case bus number."""
        valid = {int(b) for b in bus_ids}
        shown = {b for b in valid if b >= 0} or valid  # three-phase: unnamed buses are < 0
        names = None if bus_names is None else [bus_key(str(b)) for b in bus_names]
        for section in ("generators", "pv", "stations"):
            for item in getattr(self, section):
                if names is not None:  # a feeder's own names (numeric ones are ints)
                    if item.bus not in names:
                        near = [n for n in names if str(n).startswith(str(item.bus)[:2])][:5]
                        raise ConfigError(
                            f"{section}: bus {item.bus!r} does not exist in feeder "
                            f"{self.case!r} ({len(names)} buses; names like "
                            f"{', '.join(map(repr, near or names[1:6]))})")
                    root = item.bus == names[0]
                elif isinstance(item.bus, str):
                    raise ConfigError(
                        f"{section}: bus {item.bus!r} is a name, but case {self.case!r} "
                        f"numbers its buses ({min(shown)}..{max(shown)}): set bus to a number")
                else:
                    if item.bus not in valid:
                        raise ConfigError(
                            f"{section}: bus {item.bus} does not exist in case {self.case!r} "
                            f"(buses are {min(shown)}..{max(shown)})")
                    root = item.bus == root_bus
                if root:
                    raise ConfigError(
                        f"{section}: bus {item.bus} is the substation (root) bus; place the "
                        "device on a downstream bus"
                    )


SECTION_TYPES: dict[str, type] = {
    "time": TimeConfig,
    "grid": GridConfig,
    "degradation": DegradationConfig,
    "risk": RiskConfig,
    "data": DataConfig,
    "solver": SolverConfig,
}
LIST_TYPES: dict[str, type] = {
    "generators": GeneratorConfig,
    "pv": PVConfig,
    "stations": StationConfig,
}


def field_names(cls: type) -> list[str]:
    """Names of the dataclass fields of ``cls``."""
    return [f.name for f in fields(cls)]
