"""The typed summary of one run: what ``summary.json`` holds, section by section.

:func:`wdrmpc.run` builds a :class:`RunSummary`; the command line, the sweeps and the
experiments read its attributes. :meth:`RunSummary.as_dict` is the file's content, with
``schema_version`` (:data:`SCHEMA_VERSION`) first; :meth:`RunSummary.from_dict` and
:func:`read_summary` read one back, a file written before the version field included
(its layout is version 1). docs/summary-schema.md lists every key with its unit.

Each section is a frozen dataclass whose fields are the section's keys, in the file's
order. A key the file holds only when it has a value is declared ``IfSet[X] = None``
(None: absent from the file); adding a key to a section is one field. A key that no field
declares is refused (:class:`~wdrmpc.errors.SummaryError`), in a file read back and in
the plain data another stage hands over, so the schema and its documentation cannot
drift apart silently.
"""

from __future__ import annotations

import dataclasses
import json
import numbers
import os
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import (
    Annotated,
    Any,
    ClassVar,
    Self,
    TypeAlias,
    TypeVar,
    Union,
    get_args,
    get_origin,
    get_type_hints,
)

import numpy as np

from wdrmpc.config import Formulation, Method, TubeMode
from wdrmpc.dro import AllocationSummary
from wdrmpc.errors import SummaryError
from wdrmpc.evaluation import ElementShare
from wdrmpc.families import names
from wdrmpc.joint import AllocationStep, KnobCalibrationSummary, RadiusCalibrationSummary
from wdrmpc.simulation import SoftReport

__all__ = ["SCHEMA_VERSION", "ACSection", "CostSection", "PeriodsSection",
           "RegulatorsSection", "ReliabilitySection", "RiskSection", "RunSummary",
           "SoftPeriod", "Stage2Section", "TimingSection", "IfSet", "JointOnly", "read_summary"]

#: Version of the layout :meth:`RunSummary.as_dict` writes. Raise it when a key changes
#: meaning or disappears (adding a key keeps the version); a file without the field was
#: written with version 1.
#: 2: ``reliability.generator`` counts the DGs only (PV curtailment is its own
#: ``curtailment``), and a soft period's substation and curtailment rows are named for
#: their families (``periods.soft_summary``)
SCHEMA_VERSION = 2

_T = TypeVar("_T")
_IF_SET = "written only when set"
_JOINT = "written by every run the joint target plans"

#: A key the file holds only when it has a value (the field is None: the key is absent).
IfSet: TypeAlias = Annotated[_T | None, _IF_SET]
#: A risk key every run the joint target plans writes (null allowed) and others omit.
JointOnly: TypeAlias = Annotated[_T | None, _JOINT]


_HINTS: dict[str, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """The fields' annotations, resolved, with their markers (once per class)."""
    key = f"{cls.__module__}.{cls.__qualname__}"
    if key not in _HINTS:
        _HINTS[key] = get_type_hints(cls, include_extras=True)
    return _HINTS[key]


def _marker(tp: Any) -> str | None:
    if get_origin(tp) is Annotated:
        marks = [m for m in tp.__metadata__ if m in (_IF_SET, _JOINT)]
        return marks[0] if marks else None
    return None


def _plain(value: Any) -> Any:
    """JSON-ready data: sections as dicts, enums as their values, tuples as lists."""
    if isinstance(value, _Section):
        return value.as_dict()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        # a stage's record: a field whose default is None is written only when set (unless
        # its metadata says {"null": True}: written as null, absent in files before it)
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not (getattr(value, f.name) is None and f.default is None
                        and not f.metadata.get("null"))}
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _scalar_ok(tp: type, value: Any) -> bool:
    """Whether ``value`` is a ``tp`` (numpy scalars of in-memory data included)."""
    if tp is bool:
        return isinstance(value, (bool, np.bool_))
    if isinstance(value, (bool, np.bool_)):
        return False
    if tp is float:
        return isinstance(value, numbers.Real)
    if tp is int:
        return isinstance(value, numbers.Integral)
    return isinstance(value, tp)


def _is_record(tp: Any) -> bool:
    """Whether ``tp`` is a stage's plain dataclass (not a section) the summary holds."""
    return isinstance(tp, type) and dataclasses.is_dataclass(tp) and not issubclass(tp, _Section)


def _holds_records(tp: Any) -> bool:
    """Whether ``tp`` is a record or a tuple of records."""
    if get_origin(tp) is tuple:
        return _is_record(get_args(tp)[0])
    return _is_record(tp)


def _required(tp: Any) -> set[str]:
    """The fields of dataclass ``tp`` without a default: the keys a file must hold."""
    return {f.name for f in dataclasses.fields(tp) if f.default is dataclasses.MISSING
            and f.default_factory is dataclasses.MISSING}


def _record_of(kinds: list[Any], value: Any, where: str) -> Any:
    """Of records of several shapes, the one ``value`` is (an instance, or plain data whose
    keys it declares, every required one among them)."""
    for kind in kinds:
        if isinstance(value, kind):
            return kind
    if isinstance(value, Mapping):
        for kind in kinds:
            if _required(kind) <= set(value) <= {f.name for f in dataclasses.fields(kind)}:
                return kind
    raise SummaryError(f"{where} is none of {[k.__name__ for k in kinds]}: got {value!r}")


def _fields_from(tp: Any, data: Mapping[str, Any], where: str, unknown_hint: str
                 ) -> dict[str, Any]:
    """The field values of dataclass ``tp`` (a section or a stage's record) from plain
    data, each converted by its type; a key no field declares (``unknown_hint`` says what
    to do) or a required key missing is a :class:`~wdrmpc.errors.SummaryError` naming it."""
    hints = _hints(tp)
    names = {f.name for f in dataclasses.fields(tp)}
    unknown = [k for k in data if k not in names]
    if unknown:
        raise SummaryError(f"{where}: unknown key(s) {unknown} {unknown_hint}")
    need = _required(tp)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(tp):
        if f.name in data:
            values[f.name] = _convert(hints[f.name], data[f.name], f"{where}.{f.name}")
        elif f.name in need:
            raise SummaryError(f"{where}: the key {f.name!r} is missing")
    return values


def _record(tp: type, value: Mapping[str, Any], where: str) -> Any:
    """A stage's dataclass read from plain data: every field, converted by its type."""
    names = [f.name for f in dataclasses.fields(tp)]
    return tp(**_fields_from(tp, value, where, f"({tp.__name__} has {names})"))


def _convert(tp: Any, value: Any, where: str) -> Any:
    """``value`` read as the annotation ``tp``: sections, enums and tuples built, scalars
    checked; plain data (mappings, unions of scalars) kept as it is."""
    if value is None:
        return None
    if get_origin(tp) is Annotated:
        tp = get_args(tp)[0]
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return _convert(args[0], value, where)
        records = [a for a in args if _is_record(a)]
        if records:  # records of several shapes: the one whose keys the value has
            return _convert(_record_of(records, value, where), value, where)
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise SummaryError(f"{where} must be a list, got {value!r}")
        item = get_args(tp)[0]
        return tuple(_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value))
    if origin in (Mapping, dict) and _holds_records(get_args(tp)[1]):  # {key: record(s)}
        if not isinstance(value, Mapping):
            raise SummaryError(f"{where} must be a table of keys, got {value!r}")
        item = get_args(tp)[1]
        return {k: _convert(item, v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and issubclass(tp, _Section):
        if not isinstance(value, Mapping):
            raise SummaryError(f"{where} must be a table of keys, got {value!r}")
        return tp.from_dict(value, where)
    if _is_record(tp):  # another stage's frozen dataclass, held as it is typed
        if isinstance(value, tp):  # handed over by its stage as it is
            return value
        if not isinstance(value, Mapping):
            raise SummaryError(f"{where} must be a table of keys, got {value!r}")
        return _record(tp, value, where)
    if isinstance(tp, type) and issubclass(tp, Enum):
        try:
            return tp(value)
        except ValueError:
            raise SummaryError(f"{where} = {value!r} is not one of "
                               f"{[m.value for m in tp]}") from None
    if tp in (float, int, str, bool) and not _scalar_ok(tp, value):
        raise SummaryError(f"{where} must be of type {tp.__name__}, got {value!r}")
    return value


class _Section:
    """A frozen dataclass of one section: :meth:`as_dict` and :meth:`from_dict`."""

    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def _written(self, name: str, value: Any) -> bool:
        return not (value is None and _marker(_hints(type(self))[name]) == _IF_SET)

    def as_dict(self) -> dict[str, Any]:
        """The section's keys and values, in the file's order, as plain data."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if self._written(f.name, value):
                out[f.name] = _plain(value)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "summary") -> Self:
        """Read a section from plain data (a file's, or another stage's ``as_dict``).

        Raises :class:`~wdrmpc.errors.SummaryError` naming the key at fault: a required
        key missing, a key no field declares, a value of the wrong kind.
        """
        names = sorted(f.name for f in dataclasses.fields(cls))
        return cls(**_fields_from(cls, data, where, (
            f"(summary schema version {SCHEMA_VERSION} has {names}); a new key is a field "
            f"of {cls.__name__} in wdrmpc/summary.py and a line of docs/summary-schema.md")))


@dataclass(frozen=True, kw_only=True)
class ReliabilitySection(_Section):
    """Out-of-sample reliability: shares of test realisations with no violation over the
    run, jointly and per constraint family (:class:`wdrmpc.evaluation.Reliability`)."""

    joint: float
    # one rate per family of wdrmpc.families.REGISTRY (tests/test_summary.py checks it)
    soc: float
    charging_power: float
    #: the DGs' output limits (PV curtailment is ``curtailment``)
    generator: float
    #: grids with a curtailable PV unit: its curtailment within ``[0, output]``
    curtailment: IfSet[float] = None
    voltage: float
    #: three-phase feeders with unbalance limits: the voltage-unbalance limits
    voltage_unbalance: IfSet[float] = None
    #: where the AC check judged the unbalance (``ac.unbalance_reliability_ac``, then
    #: ``voltage_unbalance``): the LinDist3Flow model's own estimate of it
    voltage_unbalance_lindist3flow: IfSet[float] = None
    #: grids with rated branches: the branch (phase) thermal limits (apparent power)
    thermal: IfSet[float] = None
    #: the realised substation import within its limits (part of ``joint`` when finite)
    substation: float
    #: half-width of the 95 % interval of each rate: the larger side of ``interval95``
    #: (a Wald half-width in files without ``interval95``)
    ci95: Mapping[str, float]
    #: the largest violation seen per family, in the family's unit
    max_violation: Mapping[str, float]
    n_tests: int
    n_rounds: int
    #: the held-out PV days the tests resample (the PV families' independent draws);
    #: absent in files from before it
    n_test_days: IfSet[int] = None
    #: the (test day, EV sequence) pairs judged, ``n_tests x n_rounds``; absent before it
    n_pairs: IfSet[int] = None
    #: per family and ``joint``: the 95 % Wilson interval ``[low, high]`` of the rate over
    #: the independent draws ``interval_draws`` counts; absent in files from before it
    interval95: IfSet[Mapping[str, Sequence[float]]] = None
    #: per family and ``joint``: the independent draws its interval counts (test days for
    #: the joint and the PV families, pairs for the others); absent before it
    interval_draws: IfSet[Mapping[str, int]] = None
    #: fewer than 20 test days: the warning the run gave (the interval is wide)
    warning: IfSet[str] = None
    #: per family and ``joint``: share of realisations violating it in each applied slot
    violated_per_slot: IfSet[Mapping[str, Sequence[float]]] = None
    #: per device family: each element and the share of realisations violating it
    violated_per_element: IfSet[Mapping[str, tuple[ElementShare, ...]]] = None
    #: the joint reliability of the same plan on its own training days
    in_sample_joint: IfSet[float] = None

    def rate(self, family: str) -> float:
        """The reliability of ``joint`` or of one family, by name."""
        value = getattr(self, family, None) if family in ("joint", *names()) else None
        if not isinstance(value, float | int):
            raise KeyError(f"no reliability rate {family!r} in this summary")
        return float(value)


@dataclass(frozen=True, kw_only=True)
class RiskSection(_Section):
    """How the reliability target was met: the target, the radius and levels used, and for
    the joint target its calibration (docs/reliability.md)."""

    target: str
    guarantee: JointOnly[str] = None
    confidence: JointOnly[float] = None
    beta: float
    #: as configured: a radius in MW or ``"auto"``
    epsilon: float | str
    #: the Wasserstein radius the plan used (MW, l1 ground metric)
    epsilon_used: float
    #: the per-row level 1 - beta_i of the plan (0: the support box)
    level_used: JointOnly[float] = None
    box: JointOnly[bool] = None
    #: the per-row levels in total, per family and per period, and the method
    allocation: AllocationSummary
    #: the training-only estimate of the joint reliability
    estimate_joint: JointOnly[float] = None
    #: the calibration's candidates, losses or p-values, the chosen one (None: none ran)
    calibration: JointOnly[KnobCalibrationSummary | RadiusCalibrationSummary] = None
    planned_on_days: IfSet[int] = None
    #: the rolling guarantee's online knob theta the day was planned at (docs/backtest.md)
    knob: IfSet[float] = None
    #: union bound: the cost of the Bonferroni allocation ($) and the iterations
    bonferroni_cost: IfSet[float] = None
    allocation_steps: IfSet[tuple[AllocationStep, ...]] = None
    planning_s: JointOnly[float] = None
    warning: IfSet[str] = None

    @property
    def joint(self) -> bool:
        """Whether the run had the joint target."""
        return self.target == "joint"

    @property
    def planned_jointly(self) -> bool:
        """Whether the joint target planned the run (it names the guarantee); only then
        does the file hold the joint keys, null or not."""
        return self.guarantee is not None

    def _written(self, name: str, value: Any) -> bool:
        if _marker(_hints(type(self))[name]) == _JOINT:
            return self.planned_jointly
        return super()._written(name, value)


@dataclass(frozen=True, kw_only=True)
class CostSection(_Section):
    """Cost of the applied first steps over the run, by part ($)."""

    generation: float
    substation: float
    charging: float
    degradation: float
    #: curtailed PV, when the scenario has curtailable PV units
    curtailment: IfSet[float] = None
    total: float

    def parts(self) -> dict[str, float]:
        """The parts that make up :attr:`total`, by name."""
        return {k: v for k, v in self.as_dict().items() if k != "total"}


@dataclass(frozen=True, kw_only=True)
class TimingSection(_Section):
    """Wall times (s)."""

    offline_s: float
    stage1_s: float
    precompute_s: float
    build_s: float
    #: median over the periods of the model update plus the solve
    online_s_per_period: float
    online_s_max: float
    solve_s_per_period: float
    evaluation_s: float
    total_s: float
    ac_s: IfSet[float] = None


@dataclass(frozen=True, kw_only=True)
class SoftPeriod(_Section):
    """A period that fell back to the soft problem, with every violation in words."""

    t0: int
    violations: tuple[str, ...]


@dataclass(frozen=True, kw_only=True)
class PeriodsSection(_Section):
    """The periods of the closed loop."""

    count: int
    soft: tuple[SoftPeriod, ...]
    #: :func:`wdrmpc.simulation.soft_report`: the soft periods and, per side of a family's
    #: limits, the count and the worst element
    soft_summary: SoftReport
    #: each period's objective ($, the whole horizon's plan)
    objective: tuple[float, ...]


@dataclass(frozen=True, kw_only=True)
class Stage2Section(_Section):
    """Size of the stage-2 LP: the nodes and how many keep voltage-limit rows."""

    nodes: int
    voltage_rows: int
    voltage_rows_mode: str


@dataclass(frozen=True, kw_only=True)
class RegulatorsSection(_Section):
    """``grid.regulators = "operate"``: the regulators as OpenDSS's controls set them over
    the run's periods (docs/network.md, "Regulators and capacitors as they operate")."""

    #: ``grid.linearise_at``: "flat" or "operating-point"
    linearise_at: str
    #: the RegControls, and the steps each moves over the periods (``sum_t |tap_t -
    #: tap_{t-1}|``, the first period's move from the base solve's taps not counted)
    names: tuple[str, ...]
    tap_operations: tuple[int, ...]
    #: each period's tap positions (steps from neutral), period-major
    taps: tuple[tuple[int, ...], ...]
    #: the switchings of each capacitor over the periods
    capacitor_switchings: tuple[int, ...]
    #: the distinct stage-2 problems the periods are solved on (one per tap set; one per
    #: period at "operating-point")
    problems: int


@dataclass(frozen=True, kw_only=True)
class ACSection(_Section):
    """The AC power-flow check of the voltages (:class:`wdrmpc.evaluation.ACValidation`);
    only ``n_scenarios`` and ``error`` when it failed."""

    n_scenarios: int
    error: IfSet[str] = None
    n_periods: IfSet[int] = None
    reliability_lin: IfSet[float] = None
    reliability_ac: IfSet[float] = None
    lin_ok_ac_violated: IfSet[int] = None
    lin_violated_ac_ok: IfSet[int] = None
    max_abs_dv_pu: IfSet[float] = None
    mean_abs_dv_pu: IfSet[float] = None
    v_ac_min_pu: IfSet[float] = None
    v_ac_max_pu: IfSet[float] = None
    v_lin_min_pu: IfSet[float] = None
    v_lin_max_pu: IfSet[float] = None
    max_violation_ac_pu: IfSet[float] = None
    diverged: IfSet[int] = None
    #: grids with rated branches: the largest branch apparent power over its rating, AC
    #: and LinDistFlow, and the share of realisations over a rating
    max_loading: IfSet[float] = None
    max_loading_lin: IfSet[float] = None
    overloaded_share: IfSet[float] = None
    overloaded_share_lin: IfSet[float] = None
    #: three-phase feeders with unbalance limits: ``grid.unbalance``'s measure, the share of
    #: realisations within its limit at every three-phase bus in every period by OpenDSS's
    #: complex voltages (``reliability.voltage_unbalance`` where the check runs), its
    #: largest AC value
    unbalance_measure: IfSet[str] = None
    unbalance_reliability_ac: IfSet[float] = None
    unbalance_max_ac: IfSet[float] = None
    #: a check on its own (the reproduction's AC table); a run's are in ``timing``
    ac_s: IfSet[float] = None
    total_s: IfSet[float] = None
    power_flows_per_s: IfSet[float] = None
    scenarios_per_s: IfSet[float] = None
    #: the AC power flow finds violations the LinDistFlow plan does not see
    warning: IfSet[str] = None

    @property
    def failed(self) -> bool:
        """Whether the check could not run (``error`` says why)."""
        return self.error is not None


@dataclass(frozen=True, kw_only=True)
class RunSummary(_Section):
    """Everything a run reports, typed; ``as_dict()`` is ``summary.json``."""

    #: the layout's version: this wdrmpc's for a run, a file's own when read (a version-1
    #: file keeps its meanings, e.g. ``reliability.generator`` with PV curtailment)
    schema_version: int = SCHEMA_VERSION
    case: str
    method: Method
    formulation: Formulation
    seed: int
    #: test realisations per round
    n_tests: int
    reliability: ReliabilitySection
    risk: RiskSection
    cost: CostSection
    timing: TimingSection
    periods: PeriodsSection
    tube_mode: TubeMode
    stage2: IfSet[Stage2Section] = None
    #: the fully resolved configuration (``config_to_dict``); None in an experiment's
    #: record, which holds its parameters instead
    config: IfSet[Mapping[str, Any]] = None
    #: None: the AC check was skipped
    ac: IfSet[ACSection] = None
    #: None: the regulators held at the base solve's taps (``grid.regulators = "frozen"``)
    regulators: IfSet[RegulatorsSection] = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "summary") -> Self:
        """Read a summary of schema version 1 or 2 (with or without its ``schema_version``)."""
        version = data.get("schema_version", 1)
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise SummaryError(f"{where}: schema_version = {version!r} is not a version number "
                               "(1, 2, ...)")
        if version > SCHEMA_VERSION:
            raise SummaryError(
                f"{where} has summary schema version {version}, newer than this wdrmpc "
                f"reads ({SCHEMA_VERSION}): upgrade wdrmpc, or rerun the run with this one")
        return super().from_dict({**data, "schema_version": version}, where)

    def without_config(self) -> RunSummary:
        """The same summary without the embedded configuration."""
        return dataclasses.replace(self, config=None)


def read_summary(path: str | os.PathLike[str]) -> RunSummary:
    """Read a ``summary.json`` (any version this wdrmpc knows, or one without a version).

    Raises
    ------
    SummaryError
        The file cannot be read or is not a run summary of a known layout; the message
        names the file and the fix.
    """
    target = Path(path)
    try:
        data = json.loads(target.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SummaryError(f"{target}: cannot be read as a run summary ({exc}); rerun the "
                           "run that wrote it") from None
    if not isinstance(data, Mapping):
        raise SummaryError(f"{target}: not a run summary (a JSON table of keys); rerun "
                           "the run that wrote it")
    try:
        return RunSummary.from_dict(data, where=str(target))
    except SummaryError as exc:
        raise SummaryError(f"{exc}. The file was not written by this wdrmpc's run: rerun "
                           f"it (delete {target} first), or read it with the wdrmpc "
                           "version that wrote it") from None
