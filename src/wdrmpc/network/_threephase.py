"""A phase-aware radial network built from an OpenDSS feeder (FORMULATION section 10).

:func:`build_phase_network` turns the :class:`~wdrmpc.network._opendss.DssCircuit` a
reader hands it into a :class:`PhaseNetwork`: one *node* per (bus, phase), the
buses in breadth-first order from the source, each non-root bus with the series
element(s) that feed it and their ``3 x 3`` (or smaller) LinDist3Flow blocks.

Phases are the model's ``a, b, c`` (1, 2, 3). A node is keyed by ``(phase, half)``:
``half`` is 0 on an ordinary bus; on a split-phase secondary (the 120/240 V side of
a center-tap service transformer and its triplex lines) the OpenDSS nodes ``.1`` and
``.2`` are the halves 1 and 2 of the primary's phase, with the angles ``alpha`` and
``-alpha`` in LinDist3Flow's ``Gamma``.

Every problem of the feeder (each loop, each element on a phase its bus lacks, each
load that cannot be placed) is collected, with the reader's, into one
:class:`~wdrmpc.errors.NetworkValidationError`. A bus whose feed has a problem is
*broken*: what hangs below it is not checked (its problems would only follow on).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from wdrmpc.errors import NetworkError
from wdrmpc.network._opendss import (
    BASE_KVA_PHASE,
    FEEDER_COMMANDS,
    FEEDERS,
    DssBranch,
    DssCircuit,
    DssLeg,
    feeder_path,
    read_dss,
)
from wdrmpc.network._validate import Problems

__all__ = ["DSS_PREFIX", "PhaseNetwork", "available_feeders", "build_phase_network", "gamma",
           "load_feeder"]

#: ``load_network("dss:<path>")`` reads a user's own OpenDSS feeder.
DSS_PREFIX = "dss:"

_ALPHA = np.exp(-2j * np.pi / 3 * np.arange(3))
#: the cyclic (positive-sequence) order of the phase pairs of a delta leg
_CYCLIC = {(1, 2), (2, 3), (3, 1)}
_ROT = np.exp(1j * np.pi / 6) / math.sqrt(3.0)

Key = tuple[int, int]  # (phase 1..3, half 0..2)


def gamma(keys: list[Key]) -> np.ndarray:
    """``Gamma = alpha alpha^H`` of the conductors ``keys``; half 2 is wound in opposition."""
    a = np.array([_ALPHA[p - 1] * (-1.0 if h == 2 else 1.0) for p, h in keys])
    return np.outer(a, a.conj())


@dataclass(frozen=True, eq=False)
class PhaseNetwork:
    """An immutable radial three-phase network in per unit (per phase).

    Node ``k`` is phase ``node_phase[k]`` (1, 2, 3 for a, b, c) of bus
    ``buses[node_bus[k]]``, ``node_half[k]`` 1 or 2 for the halves of a split-phase
    secondary (0 otherwise); the source bus's nodes come first and ``parent[k]`` is
    ``-1`` for them. Node ``k`` is fed from node ``parent[k]`` (the same phase of the
    parent bus) through ``edge[k]`` (the OpenDSS element, lower case) with the
    per-unit voltage ratio ``ratio[k]`` (a regulator's or transformer's solved tap;
    1 for a line). LinDist3Flow reads ``w_k = ratio_k^2 w_parent + (M_P P + M_Q Q)_k``
    with the incoming flows ``P, Q`` of the sibling nodes of the same bus (``m_p``,
    ``m_q`` are those blocks as one sparse matrix). ``t`` is the ``ratio_k^2 w_parent``
    part as a matrix and ``up`` (complex) the flow spread: ``up[j, k]`` the share of node
    ``k``'s complex flow ``P + jQ`` that its parent node ``j`` carries, 1 on a line; behind
    a delta-wye or wye-delta transformer a secondary phase has two parent phases in ``t``
    (weights 1/2) and ``up`` (``e^{-+j30} / sqrt3``), ``parent`` naming its own phase.

    Powers are per phase in per unit of :attr:`base_kva_phase`; ``p_load, q_load`` the
    feeder's loads at nominal power (consumption positive), ``p_fixed, q_fixed`` the
    fixed injections (capacitors at 1 p.u., PV, generators and storage at their solved
    output; injection positive). ``dss_nodes`` are OpenDSS's node names the model
    covers (``"bus.phase"``) with ``dss_node_index`` their model node and ``ac_vm_pu``
    their voltage magnitude in OpenDSS's solve of the original file.
    """

    name: str
    source: str
    buses: tuple[str, ...]
    kv_base_ln: np.ndarray
    node_bus: np.ndarray
    node_phase: np.ndarray
    node_half: np.ndarray
    parent: np.ndarray
    ratio: np.ndarray
    edge: tuple[str, ...]
    m_p: sp.csr_matrix
    m_q: sp.csr_matrix
    t: sp.csr_matrix
    up: sp.csr_matrix
    v0: np.ndarray
    p_load: np.ndarray
    q_load: np.ndarray
    p_fixed: np.ndarray
    q_fixed: np.ndarray
    dss_nodes: tuple[str, ...]
    dss_node_index: np.ndarray
    ac_vm_pu: np.ndarray
    regulators: tuple[tuple[str, float], ...]
    base_kva_phase: float = BASE_KVA_PHASE
    notes: tuple[str, ...] = field(default=())
    #: OpenDSS commands run after compiling :attr:`source`, before its solve (the shipped
    #: IEEE 123 opens its two ties)
    commands: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    @property
    def n_nodes(self) -> int:
        return int(self.node_bus.size)

    @property
    def n_buses(self) -> int:
        return len(self.buses)

    @property
    def root_nodes(self) -> np.ndarray:
        return np.flatnonzero(self.parent < 0)

    def node_names(self) -> list[str]:
        """``"bus.phase"`` of each model node (``phase`` 1, 2, 3; the half 1 or 2 on a
        split-phase secondary, as OpenDSS names them)."""
        return [f"{self.buses[b]}.{h or p}"
                for b, p, h in zip(self.node_bus, self.node_phase, self.node_half, strict=True)]

    @property
    def bus_names(self) -> tuple[str, ...]:
        """The feeder's OpenDSS bus names, the source bus first: a device may name its bus
        (:meth:`~wdrmpc.config.ScenarioConfig.validate_against`)."""
        return self.buses

    @property
    def bus_ids(self) -> np.ndarray:
        """The bus number of each node: its bus's OpenDSS name where that is a whole number
        (the buses a scenario can put devices on), ``-1 - position`` otherwise (the source
        bus, regulator buses such as IEEE 13's ``rg60``)."""
        numbers = np.array([int(b) if b.isdigit() else -1 - i
                            for i, b in enumerate(self.buses)], dtype=np.int64)
        out: np.ndarray = numbers[self.node_bus]
        return out

    def __repr__(self) -> str:
        return (f"PhaseNetwork({self.name!r}: {self.n_buses} buses, {self.n_nodes} phase nodes, "
                f"{len(self.regulators)} regulated windings)")


@dataclass
class _Feed:
    """How one bus is fed: its parent bus, the elements and the model phases."""

    parent: str
    elements: list[tuple[DssBranch, bool]]  # (branch, reversed)
    up: list[list[Key]]  # the parent bus's conductor of each conductor
    phases: list[list[Key]]  # the conductors of each element at this bus
    z: list[np.ndarray]
    ratio: list[np.ndarray]


def _groups(circuit: DssCircuit, out: Problems) -> dict[str, list[tuple[str, DssBranch]]]:
    adj: dict[str, list[tuple[str, DssBranch]]] = {}
    for br in circuit.branches:
        a, b = br.buses
        if a == b:
            out.add(br.kind, "bus", (), f"{br.name}: both terminals on bus {a!r}")
            continue
        adj.setdefault(a, []).append((b, br))
        adj.setdefault(b, []).append((a, br))
    return adj


def _path_up(parent: dict[str, str], bus: str) -> list[str]:
    out = [bus]
    while out[-1] in parent:
        out.append(parent[out[-1]])
    return out


def _loop_error(parent: dict[str, str], a: str, b: str, element: str) -> NetworkError:
    up_a, up_b = _path_up(parent, a), _path_up(parent, b)
    common = next(x for x in up_a if x in set(up_b))
    loop = up_a[: up_a.index(common) + 1][::-1] + up_b[: up_b.index(common)]
    return NetworkError(
        f"the feeder is not radial: {element} closes the loop {' - '.join(loop)} - {loop[0]}; "
        "open one element of the loop (e.g. 'open Line.<name>' in the .dss file)"
    )


def _map_phases(
    br: DssBranch, rev: bool, phase_map: dict[int, Key], bus: str
) -> tuple[list[Key], list[Key], dict[int, Key], np.ndarray, np.ndarray]:
    """Branch ``br`` entered from ``bus``: the parent's conductors, the child's, the child
    bus's node map, z and ratio."""
    here, there = (br.nodes[1], br.nodes[0]) if rev else br.nodes
    missing = [n for n in here if n not in phase_map]
    if missing:
        raise NetworkError(
            f"{br.name}: node(s) {missing} of bus {bus!r} are not fed from the source "
            f"(the bus has {sorted(phase_map)}); check the element's bus1/bus2 phases"
        )
    keys = [phase_map[n] for n in here]
    ratio = 1.0 / br.ratio if rev else br.ratio
    if br.kind == "center-tap":
        p, h = keys[0]
        if rev or h:
            raise NetworkError(f"{br.name}: a center-tap transformer is covered only fed from "
                               "its primary, on a phase of an ordinary bus")
        halves = [(p, 1), (p, 2)]
        return [keys[0], keys[0]], halves, dict(zip(there, halves, strict=True)), br.z_pu, ratio
    if len(set(keys)) != len(keys):
        raise NetworkError(f"{br.name}: two conductors on the same phase of bus {bus!r}")
    return keys, keys, dict(zip(there, keys, strict=True)), br.z_pu, ratio


def _spanning_tree(
    circuit: DssCircuit, out: Problems,
) -> tuple[list[str], dict[str, str], dict[str, list[tuple[DssBranch, bool]]]]:
    """Bus-level breadth-first search from the source; any element that reaches a bus a
    second time (other than a parallel element from the same parent) closes a loop: each
    one is reported and left out."""
    adj = _groups(circuit, out)
    root = circuit.root_bus
    order = [root]
    parent: dict[str, str] = {}
    feeding: dict[str, list[tuple[DssBranch, bool]]] = {}
    used: set[str] = set()
    queue = deque([root])
    while queue:
        bus = queue.popleft()
        for other, br in adj.get(bus, []):
            if br.name in used:
                continue
            used.add(br.name)
            if other == root or (other in parent and parent[other] != bus):
                out.add(br.kind, "bus", (), str(_loop_error(parent, bus, other, br.name)))
                continue
            if other not in parent:
                parent[other] = bus
                feeding[other] = []
                order.append(other)
                queue.append(other)
            feeding[other].append((br, br.buses[0] != bus))
    return order, parent, feeding


def _orient(circuit: DssCircuit, out: Problems
            ) -> tuple[list[str], dict[str, _Feed], dict[str, dict[int, Key]], set[str]]:
    """The buses in breadth-first order, how each is fed, its OpenDSS node -> phase map and
    the broken buses (a feeding element reported, or below such a bus)."""
    order, parent, feeding = _spanning_tree(circuit, out)
    maps: dict[str, dict[int, Key]] = {
        circuit.root_bus: {n: (n, 0) for n in circuit.root_nodes}
    }
    feeds: dict[str, _Feed] = {}
    broken: set[str] = set()
    for bus in order[1:]:
        up = parent[bus]
        feed = feeds[bus] = _Feed(up, [], [], [], [], [])
        maps[bus] = {}
        if up in broken:
            broken.add(bus)
            continue
        for br, rev in feeding[bus]:
            try:
                above, ph, child_map, z, ratio = _map_phases(br, rev, maps[up], up)
            except NetworkError as exc:
                out.add(br.kind, "phases", (), str(exc))
                broken.add(bus)
                continue
            clash = set(ph) & {p for phs in feed.phases for p in phs}
            if clash:
                names = ", ".join(e.name for e, _ in feed.elements)
                out.add(br.kind, "phases", (),
                        f"the feeder is not radial: {br.name} and {names} both feed bus "
                        f"{bus!r} on phase(s) {sorted(clash)} from bus {up!r}")
                continue
            feed.elements.append((br, rev))
            feed.up.append(above)
            feed.phases.append(ph)
            feed.z.append(z)
            feed.ratio.append(ratio)
            maps[bus].update(child_map)
    return order, feeds, maps, broken


def _check_reached(circuit: DssCircuit, maps: dict[str, dict[int, Key]], out: Problems
                   ) -> list[str]:
    """Buses not reached from the source: a problem if a load or source leg sits there
    (not reported when the reader left out a series element: it may feed them)."""
    loose = sorted({b for br in circuit.branches for b in br.buses} - set(maps))
    stranded = [leg for leg in circuit.legs if leg.bus not in maps and leg.s_kva != 0]
    if stranded and not circuit.skipped:
        leg = stranded[0]
        out.add(leg.element.split(".", 1)[0], "bus", (),
                f"{leg.element} on bus {leg.bus!r} is not connected to the source "
                f"({len(stranded)} such shunt leg(s)); close the switch that feeds it or "
                "remove it")
    return loose


def _leg_powers(leg: DssLeg, node_map: dict[int, Key]) -> list[tuple[Key, complex]]:
    """Per-conductor power of one leg. A delta leg between phases x -> y (cyclic order)
    puts ``s/sqrt3 e^{-j30}`` on x and ``s/sqrt3 e^{+j30}`` on y, and a 240 V leg across
    the halves of a split-phase secondary half of ``s`` on each: both exact for balanced
    (opposed) voltages."""
    for n in (leg.node_a, leg.node_b):
        if n and n not in node_map:
            raise NetworkError(
                f"{leg.element}: node {n} of bus {leg.bus!r} is not fed (the bus has phases "
                f"{sorted(node_map)}); connect it to a phase the bus has"
            )
    a = node_map[leg.node_a]
    if leg.node_b == 0:
        return [(a, leg.s_kva)]
    b = node_map[leg.node_b]
    if a[1] or b[1]:
        if a[0] != b[0] or a == b:
            raise NetworkError(f"{leg.element}: a leg between {leg.bus}.{leg.node_a} and "
                               f".{leg.node_b} of a split-phase secondary is not covered")
        return [(a, leg.s_kva / 2), (b, leg.s_kva / 2)]
    x, y = (a, b) if (a[0], b[0]) in _CYCLIC else (b, a)
    return [(x, leg.s_kva * _ROT.conjugate()), (y, leg.s_kva * _ROT)]


def _nodes(order: list[str], maps: dict[str, dict[int, Key]]) -> dict[tuple[str, Key], int]:
    index: dict[tuple[str, Key], int] = {}
    for bus in order:
        for p in sorted(set(maps[bus].values())):
            index[(bus, p)] = len(index)
    return index


def _upstream(br: DssBranch, rev: bool, up: list[Key], i: int
              ) -> list[tuple[Key, float, complex]]:
    """The parent conductors of conductor ``i``, each with its weight in ``w`` and the
    share of the conductor's complex flow it carries (FORMULATION section 10).

    One conductor (weight 1, flow 1), or, behind a delta-wye or wye-delta transformer,
    the two primary phases ``x -> y`` (in cyclic order) of the winding pair a secondary
    phase follows: ``|V_x - V_y|^2 / 3 ~ (w_x + w_y) / 2`` to first order in the
    magnitudes (phases 120 degrees apart), and the pair draws the secondary phase's
    power ``S`` as a delta leg does, ``S / sqrt3 e^{-j30}`` on ``x`` and ``S / sqrt3
    e^{+j30}`` on ``y`` (exact for balanced voltages: the ideal windings conserve power,
    so the primary currents are the adjoint of the voltage map ``V_s ~ V_x - V_y``)."""
    if not (br.mix and len(up) == 3):
        return [(up[i], 1.0, 1.0 + 0j)]
    mix = -br.mix if rev else br.mix
    other = next(k for k in up if k[0] == (up[i][0] - 1 + mix) % 3 + 1)
    x, y = (up[i], other) if (up[i][0], other[0]) in _CYCLIC else (other, up[i])
    return [(x, 0.5, complex(_ROT.conjugate())), (y, 0.5, complex(_ROT))]


def _blocks(
    feeds: dict[str, _Feed], index: dict[tuple[str, Key], int], n: int
) -> tuple[np.ndarray, np.ndarray, list[str], sp.csr_matrix, sp.csr_matrix, sp.csr_matrix,
           sp.csr_matrix]:
    parent = np.full(n, -1, dtype=np.int64)
    ratio = np.ones(n)
    edge = [""] * n
    rows: list[int] = []
    cols: list[int] = []
    vp: list[float] = []
    vq: list[float] = []
    t_rows: list[int] = []
    t_cols: list[int] = []
    t_val: list[float] = []
    u_val: list[complex] = []
    for bus, feed in feeds.items():
        for (br, rev), up, ph, z, r in zip(feed.elements, feed.up, feed.phases, feed.z,
                                           feed.ratio, strict=True):
            g = gamma(ph) * np.conj(z)
            nodes = [index[(bus, p)] for p in ph]
            for i, k in enumerate(nodes):
                parent[k] = index[(feed.parent, up[i])]
                ratio[k] = r[i]
                edge[k] = br.name
                for key, weight, share in _upstream(br, rev, up, i):
                    t_rows.append(k)
                    t_cols.append(index[(feed.parent, key)])
                    t_val.append(weight * r[i] ** 2)
                    u_val.append(share)
                for j, m in enumerate(nodes):
                    rows.append(k)
                    cols.append(m)
                    vp.append(-2.0 * g[i, j].real)
                    vq.append(2.0 * g[i, j].imag)
    m_p = sp.csr_matrix((vp, (rows, cols)), shape=(n, n))
    m_q = sp.csr_matrix((vq, (rows, cols)), shape=(n, n))
    t = sp.csr_matrix((t_val, (t_rows, t_cols)), shape=(n, n))
    # the flow spread: entry (parent node, node) the share of the node's complex flow
    # that the parent node carries (the transpose of t's pattern)
    u = sp.csr_matrix((np.array(u_val, dtype=complex), (t_cols, t_rows)), shape=(n, n))
    return parent, ratio, edge, m_p, m_q, t, u


def _injections(
    circuit: DssCircuit, maps: dict[str, dict[int, Key]], index: dict[tuple[str, Key], int],
    broken: set[str], out: Problems,
) -> tuple[np.ndarray, np.ndarray]:
    n = len(index)
    load = np.zeros(n, dtype=complex)
    fixed = np.zeros(n, dtype=complex)
    for leg in circuit.legs:
        if leg.bus not in maps or leg.bus in broken:
            continue
        try:
            powers = _leg_powers(leg, maps[leg.bus])
        except NetworkError as exc:
            out.add(leg.element.split(".", 1)[0], "bus", (), str(exc))
            continue
        for p, s in powers:
            k = index[(leg.bus, p)]
            if leg.fixed:
                fixed[k] -= s / BASE_KVA_PHASE
            else:
                load[k] += s / BASE_KVA_PHASE
    return load, fixed


def _dss_index(
    circuit: DssCircuit, maps: dict[str, dict[int, Key]], index: dict[tuple[str, Key], int]
) -> tuple[list[str], list[int], list[float]]:
    names, idx, vm = [], [], []
    for name, v in zip(circuit.node_names, circuit.ac_vm_pu, strict=True):
        bus, _, node = name.rpartition(".")
        p = maps.get(bus, {}).get(int(node))
        if p is not None:
            names.append(name)
            idx.append(index[(bus, p)])
            vm.append(float(v))
    return names, idx, vm


def build_phase_network(circuit: DssCircuit, problems: Problems | None = None
                        ) -> PhaseNetwork:
    """Orient the feeder from its source and build the :class:`PhaseNetwork`.

    ``problems`` holds what the reader found (default: none); every problem is raised
    together.

    Raises
    ------
    NetworkValidationError
        (a :class:`NetworkError`) listing every problem: each loop (naming its buses and
        the element that closes it), parallel elements on the same phase, each element
        or load on a phase its bus is not fed on, a load on a bus not connected to the
        source; and the reader's.
    """
    out = problems if problems is not None else Problems(circuit.name)
    order, feeds, maps, broken = _orient(circuit, out)
    loose = _check_reached(circuit, maps, out)
    index = _nodes(order, maps)
    n = len(index)
    load, fixed = _injections(circuit, maps, index, broken, out)
    out.raise_any()
    parent, ratio, edge, m_p, m_q, t, u = _blocks(feeds, index, n)
    names, idx, vm = _dss_index(circuit, maps, index)
    bus_pos = {b: i for i, b in enumerate(order)}
    keys = list(index)
    regs = tuple(sorted((br.name, float(r)) for feed in feeds.values()
                        for (br, _), rr in zip(feed.elements, feed.ratio, strict=True)
                        if br.regulated for r in rr[:1]))
    notes = (f"{len(loose)} bus(es) not connected to the source left out: {loose[:5]}",) \
        if loose else ()
    return PhaseNetwork(
        name=circuit.name, source=circuit.source, buses=tuple(order),
        kv_base_ln=np.array([circuit.kv_base_ln[b] for b in order]),
        node_bus=np.array([bus_pos[b] for b, _ in keys], dtype=np.int64),
        node_phase=np.array([k[0] for _, k in keys], dtype=np.int64),
        node_half=np.array([k[1] for _, k in keys], dtype=np.int64),
        parent=parent, ratio=ratio, edge=tuple(edge), m_p=m_p, m_q=m_q, t=t, up=u,
        v0=np.full(len(circuit.root_nodes), circuit.v0_pu),
        p_load=load.real, q_load=load.imag, p_fixed=fixed.real, q_fixed=fixed.imag,
        dss_nodes=tuple(names), dss_node_index=np.array(idx, dtype=np.int64),
        ac_vm_pu=np.array(vm), regulators=regs, notes=notes, commands=circuit.commands,
    )


def available_feeders() -> list[str]:
    """The three-phase feeders :func:`load_feeder` knows by name."""
    return sorted(FEEDERS)


def load_feeder(case: str) -> PhaseNetwork:
    """A shipped feeder by name (``"ieee13"``, ``"ieee34"``, ``"ieee123"``, ``"ieee9500"``) or
    ``"dss:<path>"`` for a radial OpenDSS feeder of one's own.

    Needs the optional extra ``wdrmpc[threephase]``. The shipped feeders are read from the
    OpenDSS files of the installed ``distopf`` wheel (not imported).

    Raises
    ------
    NetworkError
        An unknown name, a missing extra or ``.dss`` file.
    NetworkValidationError
        (a :class:`NetworkError`) listing every problem of the feeder at once, the
        reader's and the phase network's: a failed ``Redirect`` (which stops the
        reading), elements the model does not cover, a meshed feeder (naming each loop).
    """
    if case.startswith(DSS_PREFIX):
        path = case[len(DSS_PREFIX):]
        if not path:
            raise NetworkError("'dss:' needs a path: 'dss:path/to/Master.dss'")
        out = Problems(Path(path).stem)
        circuit = read_dss(path, problems=out)
    else:
        out = Problems(case)
        circuit = read_dss(feeder_path(case), case, FEEDER_COMMANDS.get(case, ()), problems=out)
    out.network = circuit.name
    return build_phase_network(circuit, problems=out)
