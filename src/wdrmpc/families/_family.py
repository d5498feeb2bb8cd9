"""What a constraint family declares: its name, words and unit, where its limit sits in
a realisation, when it is present and counted in ``joint``, and how its violation is
measured (FORMULATION sections 4-7 and 10: the limits of the plan)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, Protocol

import numpy as np
import scipy.sparse as sp

if TYPE_CHECKING:
    from wdrmpc.config import GridConfig

__all__ = ["TOL", "Family", "GridView", "Readout", "Side", "SlotState", "box_violation",
           "readouts"]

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
    def unbalance_nodes(self) -> np.ndarray: ...
    @property
    def unbalance_scale(self) -> float: ...
    @property
    def unit_nodes(self) -> np.ndarray: ...
    @property
    def station_nodes(self) -> np.ndarray: ...
    @property
    def substation_p_min_mw(self) -> float: ...
    @property
    def substation_p_max_mw(self) -> float: ...


@dataclass(frozen=True, eq=False)
class Readout:
    """A network family's rows on a single-phase grid beyond the voltages: spec nodes whose
    value is affine in the nodal injections, ``offset + p_sens @ p + q_sens @ q`` (``p``,
    ``q`` the injections in MW and MVAr at the network's nodes, injection positive), held
    within the voltage rows' limits like a voltage (so the LP, the DR-CVaR margins, the
    screening and the joint target treat them as voltage rows).

    Each row belongs to an element (a branch, ...) with a limit in the family's unit;
    ``gain`` is a row's reading per unit of the family (a soft period's slack divided by it
    is in the family's unit). Built by the family's :attr:`Family.readout`.
    """

    family: str
    nodes: np.ndarray  #: (E,) the spec nodes of the rows
    p_sens: sp.csr_array  #: (E, n) reading per MW injected at each network node
    q_sens: sp.csr_array  #: (E, n) per MVAr
    offset: np.ndarray  #: (E,)
    gain: np.ndarray  #: (E,) reading per unit of the family
    element: np.ndarray  #: (E,) the element of each row
    element_node: np.ndarray  #: (M,) the network node that names each element
    limit: np.ndarray  #: (M,) each element's limit, in the family's unit

    @property
    def size(self) -> int:
        """Its rows."""
        return int(self.nodes.size)

    def values(self, p_inj: np.ndarray, q_inj: np.ndarray) -> np.ndarray:
        """``(..., E)`` the rows' readings of injections ``(..., n)`` at the network's
        nodes."""
        p, q = np.asarray(p_inj, dtype=float), np.asarray(q_inj, dtype=float)
        out: np.ndarray = (self.p_sens @ p.reshape(-1, p.shape[-1]).T
                           + self.q_sens @ q.reshape(-1, q.shape[-1]).T).T
        return (out + self.offset).reshape(*p.shape[:-1], self.size)


def readouts(grid: GridView) -> tuple[Readout, ...]:
    """The grid's :class:`Readout` rows of network families beyond the voltages
    (:attr:`~wdrmpc.mpc.Stage2Spec.readouts`); a view without any has none."""
    return tuple(getattr(grid, "readouts", ()))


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
    """What a family's :attr:`Family.readout` reads of a single-phase network (a
    :class:`~wdrmpc.network.Network` is one)."""

    @property
    def parent(self) -> np.ndarray: ...
    @property
    def bus_ids(self) -> np.ndarray: ...
    @property
    def rating_mva(self) -> np.ndarray | None: ...

    def path_matrix_sparse(self) -> sp.csr_array: ...


@dataclass(frozen=True, eq=False)
class Family:
    """One family of limits: the summary's rate of the same name, the evaluation's
    violation, the soft fallback's report and the joint target's count all read it.

    A *device* family names its quantity in a slot (:attr:`device`: the realised value
    and its limits from a :class:`SlotState`); a *network* family is a readout of the
    nodal injections (voltages), its limits ``[v_min, v_max]`` on the spec nodes
    :attr:`rows` returns, its amount that readout's violation divided by :attr:`scale`.
    A network family over a readout of its own (branch flows) declares :attr:`readout`,
    which builds its rows on a single-phase grid, and :attr:`measure`, its amount per
    element from its rows' readings (the evaluation calls it on the realisations).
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
    rows: Callable[[GridView], np.ndarray] | None = None
    scale: Callable[[GridView], float] = lambda grid: 1.0
    #: present on a grid (default: every grid)
    present: Callable[[GridView], bool] = lambda grid: True
    #: counted in ``joint`` where present (default: always; the substation only where one
    #: of its limits is finite)
    counted: Callable[[GridView], bool] = lambda grid: True
    #: a network family's rows of its own readout on a single-phase grid: from the
    #: network (:class:`TreeView`), the ``[grid]`` settings and the first spec node they
    #: take, a :class:`Readout` (None: the grid has none)
    readout: Callable[[TreeView, GridConfig, int], Readout | None] | None = None
    #: ``(M, c)`` the amount beyond each element's limit from its :class:`Readout`'s
    #: readings ``(E, c)`` (default: each row's violation of the limits over :attr:`scale`)
    measure: Callable[[Readout, np.ndarray], np.ndarray] | None = None

    def __post_init__(self) -> None:
        if (self.device is None) == (self.rows is None):
            raise ValueError(f"family {self.name!r}: declare exactly one of device or rows")
        if (self.device is None) != (self.units is None):
            raise ValueError(f"family {self.name!r}: a device family names its units (the "
                             "node of each element), a network family none")

    @property
    def network(self) -> bool:
        """Whether its limits are readouts of the nodal injections."""
        return self.rows is not None

    def readout_of(self, grid: GridView) -> Readout | None:
        """Its :class:`Readout` on a grid (None: the family has none there)."""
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
        one: a device family's units, a measured network family's elements (a branch by
        the node it feeds); none for the voltages (every node's row its own element)."""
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
