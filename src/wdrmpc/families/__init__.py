"""The constraint families: one registry that every stage reads.

A family (:class:`Family`) declares its name (the key of its rate in ``summary.json``),
its words and unit, its quantity in a realisation (a device's) or its rows in the
stage-2 problem (a network family's :class:`Rows`: linear in the grid's readings and
injections, with the limits it is judged by and the margin the plan keeps), when a grid
has it and whether ``joint`` counts it. The
evaluation measures every family of :func:`present` on the realisations, ``joint``
counts those of :func:`counted`, the summary holds a rate per family, the soft
fallback names its rows ``"<family> upper"`` / ``"lower"``, and the figures and the
console read their labels here.

Adding a network family: a module beside these with its :class:`Family` and its
:attr:`Family.declare` (and :attr:`Family.judge` if its elements are judged otherwise
than row by row), and a line in :data:`REGISTRY`; the stage-2 problem places its rows on
either grid model (``wdrmpc.mpc.place_rows``). A device family also needs its rows in the
stage-2 problem (``wdrmpc.mpc``). docs/architecture.md walks both through.
"""

from __future__ import annotations

import numpy as np

from wdrmpc.families._charging_power import CHARGING_POWER
from wdrmpc.families._curtailment import CURTAILMENT
from wdrmpc.families._family import (
    TOL,
    Branches,
    Family,
    GridView,
    PhaseBranches,
    PhaseBus,
    Readout,
    Rows,
    RowSource,
    Side,
    SlotState,
    TreeView,
    beyond,
    box_violation,
    readouts,
)
from wdrmpc.families._generator import GENERATOR
from wdrmpc.families._soc import SOC
from wdrmpc.families._substation import SUBSTATION
from wdrmpc.families._thermal import (
    K_SIDES,
    POLYGON_GAP,
    THERMAL,
    branch_ratings,
    phase_rating_amps,
)
from wdrmpc.families._unbalance_measures import (
    line_magnitudes,
    lvur,
    pvur,
    sequence_components,
    vuf,
)
from wdrmpc.families._voltage import VOLTAGE
from wdrmpc.families._voltage_unbalance import VOLTAGE_UNBALANCE

__all__ = [
    "CHARGING_POWER",
    "CURTAILMENT",
    "GENERATOR",
    "K_SIDES",
    "POLYGON_GAP",
    "REGISTRY",
    "SOC",
    "SUBSTATION",
    "THERMAL",
    "TOL",
    "VOLTAGE",
    "VOLTAGE_UNBALANCE",
    "Branches",
    "Family",
    "GridView",
    "PhaseBranches",
    "PhaseBus",
    "Readout",
    "RowSource",
    "Rows",
    "Side",
    "SlotState",
    "TreeView",
    "beyond",
    "box_violation",
    "branch_ratings",
    "by_name",
    "counted",
    "counted_names",
    "line_magnitudes",
    "lvur",
    "names",
    "network_owner",
    "phase_rating_amps",
    "present",
    "present_names",
    "pvur",
    "readouts",
    "sequence_components",
    "vuf",
]

#: Every family, in the order tables, figures and ``summary.json`` list them.
REGISTRY: tuple[Family, ...] = (
    SOC,
    CHARGING_POWER,
    GENERATOR,
    CURTAILMENT,
    VOLTAGE,
    VOLTAGE_UNBALANCE,
    THERMAL,
    SUBSTATION,
)

_BY_NAME = {f.name: f for f in REGISTRY}


def names() -> tuple[str, ...]:
    """The name of every registered family."""
    return tuple(_BY_NAME)


def by_name(name: str) -> Family:
    """The family called ``name``; a :class:`KeyError` names the known ones."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no constraint family {name!r}; the families are "
                       f"{', '.join(_BY_NAME)}") from None


def present(grid: GridView) -> tuple[Family, ...]:
    """The families a grid has (the evaluation measures each)."""
    return tuple(f for f in REGISTRY if f.present(grid))


def counted(grid: GridView) -> tuple[Family, ...]:
    """The families whose violations count in ``joint`` on a grid."""
    return tuple(f for f in present(grid) if f.counted(grid))


def network_owner(grid: GridView) -> tuple[tuple[Family, ...], np.ndarray]:
    """The network families a grid has, and the position among them of the family whose
    readout each node is (``(n,)``; -1 for the root): the evaluation groups nodes by it,
    the soft fallback names a row's family by it."""
    net = tuple(f for f in present(grid) if f.network)
    owner = np.full(grid.n_nodes, -1, dtype=np.int64)
    for i, f in enumerate(net):
        owner[f.nodes(grid)] = i
    return net, owner


def present_names(grid: GridView) -> tuple[str, ...]:
    """:func:`present`'s names."""
    return tuple(f.name for f in present(grid))


def counted_names(grid: GridView) -> tuple[str, ...]:
    """:func:`counted`'s names."""
    return tuple(f.name for f in counted(grid))
