"""What a constraint family declares: its name, words and unit, where its limit sits in
a realisation, when it is present and counted in ``joint``, and how its violation is
measured (FORMULATION sections 4-7 and 10: the limits of the plan)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from enum import StrEnum
from typing import TYPE_CHECKING, Protocol

import numpy as np
import scipy.sparse as sp

if TYPE_CHECKING:
    from wdrmpc.config import GridConfig

__all__ = ["TOL", "Branches", "Family", "GridView", "PhaseBranches", "PhaseBus", "Readout",
           "RowSource", "Rows", "Side", "SlotState", "box_violation", "readouts"]

#: A realised value beyond its limit by more than this counts as a violation.
TOL = 1e-7


class Side(StrEnum):
    """The side of a two-sided limit."""

    UPPER = "upper"
    LOWER = "lower"


class GridView(Protocol):
    """What a family reads of a problem (a :class:`~wdrmpc.mpc.Stage2Spec` is one)."""

    @property
    def n_nodes(self) -> int: ...
    @property
    def n_dg(self) -> int: ...
    @property
    def n_curtailment(self) -> int: ...
    @property
    def unit_nodes(self) -> np.ndarray: ...
    @property
    def station_nodes(self) -> np.ndarray: ...
    @property
    def substation_p_min_mw(self) -> float: ...
    @property
    def substation_p_max_mw(self) -> float: ...


@dataclass(frozen=True, eq=False)
class Rows:
    """A network family's rows in the stage-2 problem, as the family declares them
    (:attr:`Family.declare`), in the family's own unit: ``E`` rows, each

        x = offset + v_sens @ v + p_sens @ p + q_sens @ q,

    ``v`` the grid's readings at its own nodes (voltage magnitudes; on a phase grid also
    a balanced node's mean of its phases), ``p``, ``q`` the net injections there (MW,
    MVAr, injection positive). The evaluation judges row ``k`` by ``[lo_k, hi_k]`` (or
    the family's :attr:`Family.judge` judges its elements from the rows' values); the
    plan keeps ``[lo_k + margin_k, hi_k - margin_k]`` with the row's DR-CVaR margin under
    the decision rule, and the screening leaves out rows that cannot bind, as for every
    limit row of the LP (:mod:`wdrmpc.mpc`, which places them: :class:`Readout`).

    Each row belongs to an element (a branch, a phase of a bus): ``element`` ``(E,)`` its
    position among the ``M`` elements, ``element_node`` ``(M,)`` the grid node that
    names each element (its bus), ``limit`` ``(M,)`` each element's limit in the family's
    unit (what :attr:`Family.judge` compares with). ``words`` (optional, ``(E,)``): what
    each row is, in words, where the family's :attr:`Family.element` is not enough
    (``"phase a of bus"``); ``names`` (optional): each row's name in the outputs.
    """

    family: str
    v_sens: sp.csr_array  #: (E, n) per unit of each grid node's reading
    p_sens: sp.csr_array  #: (E, n) per MW injected at each grid node
    q_sens: sp.csr_array  #: (E, n) per MVAr
    offset: np.ndarray  #: (E,)
    lo: np.ndarray  #: (E,) the limits the evaluation judges a row by
    hi: np.ndarray  #: (E,)
    margin: np.ndarray  #: (E,) what the plan keeps inside them (the family's unit)
    element: np.ndarray  #: (E,) the element of each row
    element_node: np.ndarray  #: (M,) the grid node that names each element
    limit: np.ndarray  #: (M,) each element's limit, in the family's unit
    words: tuple[str, ...] = ()
    names: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """Its rows."""
        return int(self.offset.size)

    def values(self, v: np.ndarray, p_inj: np.ndarray, q_inj: np.ndarray) -> np.ndarray:
        """``(..., E)`` the rows' values (the family's unit) of readings and injections
        ``(..., n)`` at the grid's nodes."""
        return _affine(self.v_sens, self.p_sens, self.q_sens, self.offset, v, p_inj, q_inj)


def _affine(a_v: sp.csr_array, a_p: sp.csr_array, a_q: sp.csr_array, const: np.ndarray,
            v: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``(..., E)``: ``a_p @ p + a_q @ q + a_v @ v + const`` over the last axis."""
    p, q, v = (np.asarray(a, dtype=float) for a in (p, q, v))
    lead = p.shape[:-1]
    out: np.ndarray = (a_p @ p.reshape(-1, p.shape[-1]).T
                       + a_q @ q.reshape(-1, q.shape[-1]).T).T
    if a_v.nnz:
        out = out + (a_v @ v.reshape(-1, v.shape[-1]).T).T
    return (out + const).reshape(*lead, const.size)


@dataclass(frozen=True, eq=False)
class Readout:
    """A family's :class:`Rows` as the stage-2 problem holds them (placed by
    :func:`wdrmpc.mpc.place_rows`): spec nodes ``nodes`` after the grid's own, each
    reading ``mid + gain (x - centre)`` for the row's value ``x`` (the LP's limit rows
    share one scale: the plan's interval of each row maps onto the plan's voltage band,
    so that one tolerance of the screening and of the projected cuts means the same
    share of every limit; CVaR is positively homogeneous and translation equivariant,
    so the margins are exact). ``p_sens``, ``q_sens``, ``v_sens`` and ``const`` are the
    readings' map, the row map scaled by ``gain``.
    """

    rows: Rows
    nodes: np.ndarray  #: (E,) the spec nodes of the rows
    mid: float
    centre: np.ndarray  #: (E,)
    gain: np.ndarray  #: (E,) reading per unit of the family
    v_sens: sp.csr_array
    p_sens: sp.csr_array
    q_sens: sp.csr_array
    const: np.ndarray  #: (E,)

    @property
    def family(self) -> str:
        return self.rows.family

    @property
    def size(self) -> int:
        """Its rows."""
        return int(self.nodes.size)

    @property
    def element(self) -> np.ndarray:
        return self.rows.element

    @property
    def element_node(self) -> np.ndarray:
        return self.rows.element_node

    @property
    def limit(self) -> np.ndarray:
        return self.rows.limit

    def readings(self, v: np.ndarray, p_inj: np.ndarray, q_inj: np.ndarray) -> np.ndarray:
        """``(..., E)`` the rows' readings of grid readings and injections ``(..., n)``."""
        return _affine(self.v_sens, self.p_sens, self.q_sens, self.const, v, p_inj, q_inj)

    def readings_of_values(self, x: np.ndarray) -> np.ndarray:
        """The readings of row values ``x`` in the family's unit (rows first)."""
        v = np.asarray(x, dtype=float)
        shape = (-1,) + (1,) * (v.ndim - 1)
        out: np.ndarray = self.mid + self.gain.reshape(shape) * (v - self.centre.reshape(shape))
        return out

    def unit_values(self, readings: np.ndarray) -> np.ndarray:
        """The rows' values in the family's unit from their readings (rows first)."""
        r = np.asarray(readings, dtype=float)
        shape = (-1,) + (1,) * (r.ndim - 1)
        out: np.ndarray = (self.centre.reshape(shape)
                           + (r - self.mid) / self.gain.reshape(shape))
        return out


def readouts(grid: GridView) -> tuple[Readout, ...]:
    """The grid's placed rows of the families that declare their own
    (:attr:`~wdrmpc.mpc.Stage2Spec.readouts`); a view without any has none."""
    return tuple(getattr(grid, "readouts", ()))


@dataclass(frozen=True, eq=False)
class Branches:
    """A radial single-phase tree's branches, as a family declares rows on them: the
    branch into each non-root node ``j`` carries the lossless sum of the consumption
    below ``j`` (``below`` ``(n - 1, n)``: 1 where node ``k`` is ``j`` or below it), and
    ``rating_mva`` ``(n,)`` each node's branch rating (NaN: unrated; None: no ratings)."""

    parent: np.ndarray
    below: sp.csr_array
    rating_mva: np.ndarray | None


@dataclass(frozen=True, eq=False)
class PhaseBus:
    """A three-phase bus of a phase grid: its name and its phase nodes ``(a, b, c)``."""

    name: str
    nodes: np.ndarray


@dataclass(frozen=True, eq=False)
class PhaseBranches:
    """A phase grid's branch phases, as a family declares rows on them: the branch phase
    feeding each non-source phase node ``node`` ``(M,)`` (a grid node), its ratings as the
    source reads them, ``line_amps`` ``(M,)`` a line's conductor rating (A) and
    ``trafo_kva`` ``(M,)`` a transformer's kVA per phase (NaN where not), ``kv_ln`` ``(M,)``
    the line-to-neutral base (kV) of the node's bus and ``words`` ``(M,)`` each in words
    (``"phase a of the branch to bus"``). ``flows(k)`` gives the LinDist3Flow flows into
    the nodes ``node[k]`` as four ``(len(k), n_base)`` maps of the net injections at the
    grid's nodes (MW, MVAr, injection positive): ``dP/dp, dP/dq, dQ/dp, dQ/dq`` (MW and
    MVAr, sending towards the node positive; lossless, no constant term)."""

    node: np.ndarray
    line_amps: np.ndarray
    trafo_kva: np.ndarray
    kv_ln: np.ndarray
    words: tuple[str, ...]
    flows: Callable[[np.ndarray], tuple[sp.csr_array, sp.csr_array, sp.csr_array,
                                        sp.csr_array]]


class RowSource(Protocol):
    """What a family reads of a grid to declare its :class:`Rows` (each grid model's
    source answers for itself: a tree has branches and no phases, a phase grid phases)."""

    @property
    def n_base(self) -> int:
        """The grid's own nodes (the rows' columns)."""
        ...

    def branches(self) -> Branches | None:
        """The tree's branches (None: the grid has no single-phase branch flows)."""
        ...

    def phase_buses(self) -> tuple[PhaseBus, ...]:
        """The buses with phases a, b and c whose voltages are not fixed (none on a
        tree)."""
        ...

    def phase_branches(self) -> PhaseBranches | None:
        """The phase grid's branch phases (None on a tree)."""
        ...


@dataclass(frozen=True, eq=False)
class SlotState:
    """The realised device quantities of one slot with the realisation axis last
    (``c`` realisations), and their limits (broadcastable to the quantity)."""

    soc: np.ndarray  # (S, c) SoC at the slot's end (MWh)
    soc_lo: np.ndarray
    soc_hi: np.ndarray
    pb: np.ndarray  # (S, c) battery power (MW)
    pb_lo: np.ndarray
    pb_hi: np.ndarray
    #: (G, c) every rule generator's output: the DGs, then the PV curtailment units
    #: (``-curtailed MW``; :attr:`~wdrmpc.mpc.Stage2Spec.curtail_pv`)
    pg: np.ndarray
    pg_lo: np.ndarray
    pg_hi: np.ndarray
    n_dg: int
    p0: np.ndarray  # (c,) substation import (MW)
    p0_lo: float
    p0_hi: float


def beyond(x: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float) -> np.ndarray:
    """``(E, c)`` how far each element is beyond the nearer of its limits,
    ``max(lo_e - x_e, x_e - hi_e)`` (negative inside them; a ``(c,)`` quantity is one
    element)."""
    out: np.ndarray = np.atleast_2d(np.maximum(np.asarray(lo) - x, x - np.asarray(hi)))
    return out


def box_violation(x: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float
                  ) -> np.ndarray:
    """``max_e max(lo_e - x_e, x_e - hi_e, 0)`` over the element axis 0, per realisation."""
    out: np.ndarray = beyond(x, lo, hi).max(axis=0, initial=0.0)
    return out


Bounds = tuple[np.ndarray, np.ndarray | float, np.ndarray | float]


class TreeView(Protocol):
    """What :func:`~wdrmpc.families.branch_ratings` reads of a single-phase network (a
    :class:`~wdrmpc.network.Network` is one)."""

    @property
    def parent(self) -> np.ndarray: ...
    @property
    def rating_mva(self) -> np.ndarray | None: ...


_DERIVED = "_wdrmpc_derived"


def _is_derived(fn: object) -> bool:
    """Whether ``fn`` is one a declaring :class:`Family` set from its rows."""
    return bool(getattr(fn, _DERIVED, False))


@dataclass(frozen=True, eq=False)
class Family:
    """One family of limits: the summary's rate of the same name, the evaluation's
    violation, the soft fallback's report and the joint target's count all read it.

    A *device* family names its quantity in a slot (:attr:`device`: the realised value
    and its limits from a :class:`SlotState`). A *network* family limits readings of the
    nodal injections: the voltages are the grid's own nodes (:attr:`rows` returns them);
    any other network family declares its rows (:attr:`declare`: a :class:`Rows` from the
    grid's :class:`RowSource` and the ``[grid]`` settings), which the stage-2 problem
    places after the grid's nodes on either grid model (:func:`wdrmpc.mpc.place_rows`),
    and optionally :attr:`judge`, its amount per element from its rows' values (the
    circle of a branch's octagon rows); without one each row is judged by its own
    ``[lo, hi]``. For a declaring family :attr:`rows`, :attr:`scale`, :attr:`measure`
    and :attr:`present` follow from its placed rows and are not given.
    """

    name: str  #: the key of ``reliability`` in ``summary.json`` and of every table
    label: str  #: the limits in words (figures, reports)
    unit: str  #: of its violations
    #: the soft fallback's words for its rows: ``"<soft_name> upper"`` / ``"... lower"``
    soft_name: str
    #: the plan's rows of each side in words, ``(upper, lower)``, as a soft period reports
    #: the ones that needed slack
    row_labels: tuple[str, str]
    #: what one of its elements is, before its bus (``"station at bus"``)
    element: str
    #: its rate depends on the PV errors, which the test draws resample from the held-out
    #: days: its interval counts days, not draws (:func:`wdrmpc.evaluation.evaluate`)
    reads_pv_days: bool
    device: Callable[[SlotState], Bounds] | None = None
    #: a device family's elements: the node of each, in the order of :attr:`device`'s
    #: quantity (the stations, the DGs, the PV units' curtailment, the substation)
    units: Callable[[GridView], np.ndarray] | None = None
    #: a network family's spec nodes (the voltages: the grid's own nodes)
    rows: Callable[[GridView], np.ndarray] | None = None
    #: a network family's reading per unit of the family (its rows' violation of the
    #: voltage limits over it is the family's amount)
    scale: Callable[[GridView], float] = lambda grid: 1.0
    #: present on a grid (default: every grid; a declaring family where it has rows)
    present: Callable[[GridView], bool] = lambda grid: True
    #: counted in ``joint`` where present (default: always; the substation only where one
    #: of its limits is finite)
    counted: Callable[[GridView], bool] = lambda grid: True
    #: a network family's own rows: from the grid (:class:`RowSource`) and the ``[grid]``
    #: settings, its :class:`Rows` (None: the grid has none)
    declare: Callable[[RowSource, GridConfig], Rows | None] | None = None
    #: ``(M, c)`` the amount beyond each element's limit from its rows' values ``(E, c)``
    #: in the family's unit (default: each row by its own ``[lo, hi]``)
    judge: Callable[[Rows, np.ndarray], np.ndarray] | None = None
    #: ``(M, c)`` :attr:`judge` of a placed :class:`Readout`'s readings ``(E, c)`` (set
    #: from :attr:`judge`; the evaluation calls it)
    measure: Callable[[Readout, np.ndarray], np.ndarray] | None = None

    def __post_init__(self) -> None:
        rows = self.rows is not None and not _is_derived(self.rows)
        given = [self.device is not None, rows, self.declare is not None]
        if sum(given) != 1:
            raise ValueError(f"family {self.name!r}: declare exactly one of device, rows "
                             "(the grid's own nodes) or declare (rows of its own)")
        if (self.device is None) != (self.units is None):
            raise ValueError(f"family {self.name!r}: a device family names its units (the "
                             "node of each element), a network family none")
        if self.judge is not None and self.declare is None:
            raise ValueError(f"family {self.name!r}: only a family that declares its rows "
                             "judges them")
        if self.declare is None:
            if self.measure is not None and not _is_derived(self.measure):
                raise ValueError(f"family {self.name!r}: a family that declares its rows "
                                 "gives a judge, not a measure")
            return
        defaults = {f.name: f.default for f in fields(self)}
        for name in ("scale", "present", "measure"):
            value = getattr(self, name)
            if value is not defaults[name] and not _is_derived(value):
                raise ValueError(f"family {self.name!r}: a family that declares its rows "
                                 f"has its {name} from them; leave {name} out")
        # what follows from the placed rows (object.__setattr__: the dataclass is frozen;
        # marked, so that dataclasses.replace derives them afresh)
        judge = self.judge
        derived = {
            "rows": lambda grid: self._declared_nodes(grid),
            "present": lambda grid: self.readout_of(grid) is not None,
            "scale": lambda grid: self._declared_scale(grid),
            "measure": None if judge is None
            else (lambda ro, v: judge(ro.rows, ro.unit_values(v))),
        }
        for name, fn in derived.items():
            if fn is not None:
                setattr(fn, _DERIVED, True)
            object.__setattr__(self, name, fn)

    def _declared_nodes(self, grid: GridView) -> np.ndarray:
        ro = self.readout_of(grid)
        return np.zeros(0, dtype=np.int64) if ro is None else ro.nodes

    def _declared_scale(self, grid: GridView) -> float:
        """A row-judged family's one reading per unit (its rows share it)."""
        ro = self.readout_of(grid)
        if ro is None:
            return 1.0
        if self.judge is None and np.ptp(ro.gain) > 1e-12 * float(np.max(ro.gain)):
            raise ValueError(f"family {self.name!r} is judged row by row: its rows must "
                             "share one scale")
        return float(ro.gain[0])

    @property
    def network(self) -> bool:
        """Whether its limits are readouts of the nodal injections."""
        return self.rows is not None

    def readout_of(self, grid: GridView) -> Readout | None:
        """Its placed rows on a grid (None: the family has none there)."""
        return next((r for r in readouts(grid) if r.family == self.name), None)

    def row_scale(self, grid: GridView, nodes: np.ndarray) -> np.ndarray:
        """Each row node's reading per unit of the family: :attr:`scale`, or its
        :class:`Readout`'s gain."""
        nodes = np.asarray(nodes, dtype=np.int64)
        ro = self.readout_of(grid)
        if ro is None:
            return np.full(nodes.size, float(self.scale(grid)))
        out: np.ndarray = ro.gain[np.searchsorted(ro.nodes, nodes)]
        return out

    def element_nodes(self, grid: GridView) -> np.ndarray:
        """The node naming each element whose violations the evaluation counts one by
        one: a device family's units, a judged network family's elements (a branch by
        the node it feeds); none for a family judged row by row."""
        if self.units is not None:
            return self.unit_nodes(grid)
        ro = self.readout_of(grid)
        if ro is None or self.measure is None:
            return np.zeros(0, dtype=np.int64)
        return np.asarray(ro.element_node, dtype=np.int64)

    def limit(self, side: Side) -> str:
        """The soft fallback's name of one side of its limits (``"voltage lower"``)."""
        return f"{self.soft_name} {side}"

    def row_label(self, side: Side) -> str:
        """The plan's rows of one side in words."""
        return self.row_labels[0 if side is Side.UPPER else 1]

    def nodes(self, grid: GridView) -> np.ndarray:
        """The spec nodes whose readouts a network family limits (sorted, non-root)."""
        if self.rows is None:
            raise TypeError(f"family {self.name!r} is a device family: it has no readout")
        return np.asarray(self.rows(grid), dtype=np.int64)

    def unit_nodes(self, grid: GridView) -> np.ndarray:
        """The node of each element of a device family (:attr:`units`)."""
        if self.units is None:
            raise TypeError(f"family {self.name!r} is a network family: its rows are "
                            "readouts, not units")
        return np.asarray(self.units(grid), dtype=np.int64)

    def element_beyond(self, state: SlotState) -> np.ndarray:
        """``(E, c)`` how far each element of a device family (a station, a DG, a PV unit,
        the substation) is beyond its limits in one slot (:func:`beyond`): its
        violation where positive, ``> TOL`` where it counts."""
        if self.device is None:
            raise TypeError(f"family {self.name!r} is a network family: its violation "
                            "is a readout of the injections (wdrmpc.evaluation)")
        return beyond(*self.device(state))

    def slot_violation(self, state: SlotState) -> np.ndarray:
        """``(c,)`` the largest violation of a device family in one slot (0 where none)."""
        out: np.ndarray = self.element_beyond(state).max(axis=0, initial=0.0)
        return out
