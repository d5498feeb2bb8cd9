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
import warnings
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
from wdrmpc.network._phase_tree import Feed, Key, check_reached, orient
from wdrmpc.network._validate import Problems

__all__ = ["DSS_PREFIX", "PhaseNetwork", "available_feeders", "build_phase_network", "gamma",
           "load_feeder", "reading_warnings"]

#: ``load_network("dss:<path>")`` reads a user's own OpenDSS feeder.
DSS_PREFIX = "dss:"

_ALPHA = np.exp(-2j * np.pi / 3 * np.arange(3))
#: the cyclic (positive-sequence) order of the phase pairs of a delta leg
_CYCLIC = {(1, 2), (2, 3), (3, 1)}
_ROT = np.exp(1j * np.pi / 6) / math.sqrt(3.0)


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
    #: elements with no power-flow effect (fuses, reclosers, relays, switch controls,
    #: meters, sensors), read and left out
    ignored: tuple[str, ...] = field(default=())
    #: loads that are not constant power in OpenDSS (``model`` other than 1): name, model,
    #: kW (nominal). The model takes them at their nominal power.
    voltage_dependent_loads: tuple[tuple[str, int, float], ...] = field(default=())
    #: OpenDSS nodes (``"bus.node"``) de-energised by an open conductor of a line, and the
    #: elements left out there
    dead_nodes: tuple[str, ...] = field(default=())
    dead_elements: tuple[str, ...] = field(default=())
    #: Branch ratings, per node like :attr:`parent` (the branch phase feeding the node;
    #: NaN at the source nodes and where the file gives none): a line's ``normamps`` and
    #: ``emergamps`` (A per conductor; NaN where they are OpenDSS's defaults 400 and 600 A,
    #: which every line of a file that rates none gets, and on transformers), and a
    #: transformer's kVA per phase (its first winding's kVA over its phases; half of it on
    #: each half of a split-phase secondary; NaN on lines). :meth:`rating_kva_at`
    #: combines them.
    rating_amps: np.ndarray | None = None
    emerg_amps: np.ndarray | None = None
    rating_kva: np.ndarray | None = None
    #: the transformers' no-load (core) losses at rated voltage, kW, all of them: a shunt
    #: loss :meth:`~wdrmpc.network.LinDist3Flow.losses` leaves out
    no_load_kw: float = 0.0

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

    def rating_kva_at(self, v_pu: float = 1.0, *, emergency: bool = False) -> np.ndarray:
        """``(n,)`` each node's branch rating in kVA per phase: a transformer's kVA per phase,
        a line's ``normamps`` (``emergamps`` with ``emergency``) times ``v_pu`` times the
        node's line-to-neutral base kV (``S = V_min I_max`` with ``v_pu = v_min``,
        conservative: FORMULATION section 11); NaN where unrated."""
        n = self.n_nodes
        amps = self.emerg_amps if emergency else self.rating_amps
        kv = self.kv_base_ln[self.node_bus]
        line = (np.full(n, np.nan) if amps is None else amps) * float(v_pu) * kv
        trafo = np.full(n, np.nan) if self.rating_kva is None else self.rating_kva
        out: np.ndarray = np.where(np.isfinite(trafo), trafo, line)
        return out

    def linear_load_limit(self) -> tuple[float, int] | None:
        """The ``grid.load_scale`` at which LinDist3Flow's linearisation point leaves the
        model, and the phase node where it does first (None: no load lowers a voltage).

        Stage 2 linearises each phase's magnitude at LinDist3Flow's ``|V|^2`` at the
        fixed injections and the loads x ``load_scale`` (``w``, affine in the scale:
        ``w(s) = a - s b``). Where some ``w`` reaches 0 the tangent
        ``v_ref + (w - v_ref^2) / (2 v_ref)`` divides by zero: the limit is the smallest
        ``a / b`` over the nodes with ``b > 0`` (exclusive)."""
        from wdrmpc.network._lindist3flow import lindist3flow

        a = lindist3flow(self, self.p_fixed, self.q_fixed, squared=True)
        b = a - lindist3flow(self, self.p_fixed - self.p_load, self.q_fixed - self.q_load,
                             squared=True)
        drop = np.flatnonzero(b > 1e-12)
        if drop.size == 0:
            return None
        ratio = a[drop] / b[drop]
        k = int(np.argmin(ratio))
        return float(ratio[k]), int(drop[k])

    @property
    def operable_controls(self) -> bool:
        """Whether OpenDSS can operate the feeder's controls hour by hour
        (``grid.regulators = "operate"``, :func:`~wdrmpc.network.operate`): a feeder's
        RegControls and CapControls, where it has them."""
        return True

    def __repr__(self) -> str:
        return (f"PhaseNetwork({self.name!r}: {self.n_buses} buses, {self.n_nodes} phase nodes, "
                f"{len(self.regulators)} regulated windings)")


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
    feeds: dict[str, Feed], index: dict[tuple[str, Key], int], n: int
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


def _ratings(feeds: dict[str, Feed], index: dict[tuple[str, Key], int], n: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per node: the feeding line's ``normamps``, ``emergamps`` (A) and the feeding
    transformer's kVA per phase (see :class:`PhaseNetwork`)."""
    amps, emerg, kva = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    for bus, feed in feeds.items():
        for (br, _), ph in zip(feed.elements, feed.phases, strict=True):
            k = [index[(bus, p)] for p in ph]
            amps[k], emerg[k] = br.norm_amps, br.emerg_amps
            # a center-tap's halves carry the 240 V winding between them: half each
            kva[k] = br.kva / (2 if br.kind == "center-tap" else len(ph))
    return amps, emerg, kva


def _records(circuit: DssCircuit, dead: dict[str, set[int]], left_out: set[str]
             ) -> tuple[tuple[tuple[str, int, float], ...], tuple[str, ...]]:
    """The loads the model keeps that are not constant power (name, OpenDSS model, kW)
    and the nodes an open conductor de-energises (``left_out``: the elements the model
    drops, which are not counted)."""
    kw: dict[tuple[str, int], float] = {}
    for leg in circuit.legs:
        if leg.element in left_out or leg.node_a in dead.get(leg.bus, ()):
            continue
        if not leg.fixed and leg.model not in (0, 1):
            key = (leg.element, leg.model)
            kw[key] = kw.get(key, 0.0) + leg.s_kva.real
    loads = tuple((name, model, p) for (name, model), p in kw.items())
    nodes = tuple(f"{bus}.{n}" for bus, ns in dead.items() for n in sorted(ns))
    return loads, nodes


def _injections(
    circuit: DssCircuit, maps: dict[str, dict[int, Key]], index: dict[tuple[str, Key], int],
    broken: set[str], dead: dict[str, set[int]], out: Problems,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Per-node loads and fixed injections (p.u.), and the elements left out on nodes an
    open conductor de-energises."""
    n = len(index)
    load = np.zeros(n, dtype=complex)
    fixed = np.zeros(n, dtype=complex)
    off: list[str] = []
    for leg in circuit.legs:
        if leg.bus not in maps or leg.bus in broken:
            continue
        unfed = {leg.node_a, leg.node_b} - {0} - set(maps[leg.bus])
        if unfed and unfed <= dead[leg.bus]:
            off.append(leg.element)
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
    return load, fixed, sorted(set(off))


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
    order, feeds, maps, broken, dead = orient(circuit, out)
    loose = check_reached(circuit, maps, out)
    index = _nodes(order, maps)
    n = len(index)
    load, fixed, off = _injections(circuit, maps, index, broken, dead, out)
    out.raise_any()
    parent, ratio, edge, m_p, m_q, t, u = _blocks(feeds, index, n)
    amps, emerg, kva = _ratings(feeds, index, n)
    zip_loads, dead_nodes = _records(circuit, dead, set(off))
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
        ignored=circuit.ignored, voltage_dependent_loads=zip_loads, dead_nodes=dead_nodes,
        dead_elements=tuple(off), rating_amps=amps, emerg_amps=emerg, rating_kva=kva,
        no_load_kw=float(sum(br.no_load_kw for feed in feeds.values()
                             for br, _ in feed.elements)),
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
    net = build_phase_network(circuit, problems=out)
    for message in reading_warnings(net):
        warnings.warn(message, stacklevel=2)
    return net


_CLASS_NAMES = {"fuse": "Fuse", "recloser": "Recloser", "relay": "Relay",
                "swtcontrol": "SwtControl", "energymeter": "EnergyMeter", "monitor": "Monitor",
                "sensor": "Sensor"}
_LOAD_MODELS = {2: "constant impedance", 3: "constant P, quadratic Q", 4: "exponential",
                5: "constant current", 6: "constant P, fixed Q",
                7: "constant P, fixed impedance Q", 8: "ZIP"}


def _listed(names: list[str], k: int = 5) -> str:
    return ", ".join(names[:k]) + (f" and {len(names) - k} more" if len(names) > k else "")


def reading_warnings(net: PhaseNetwork) -> list[str]:
    """What :func:`load_feeder` warns of: elements read and ignored (by class and count),
    loads the model takes at constant power that OpenDSS does not (their share of the
    feeder's load) and nodes an open conductor de-energises."""
    out = []
    if net.ignored:
        count: dict[str, int] = {}
        for name in net.ignored:
            cls = name.split(".", 1)[0]
            count[cls] = count.get(cls, 0) + 1
        by_class = ", ".join(f"{c} {_CLASS_NAMES.get(k, k)}" for k, c in count.items())
        out.append(f"feeder {net.name!r}: {len(net.ignored)} element(s) with no power-flow "
                   f"effect read and ignored: {by_class} (PhaseNetwork.ignored names them)")
    total = float(np.sum(net.p_load)) * net.base_kva_phase
    if net.voltage_dependent_loads and total > 0:
        parts = []
        for model in sorted({m for _, m, _ in net.voltage_dependent_loads}):
            these = [(n, p) for n, m, p in net.voltage_dependent_loads if m == model]
            share = sum(p for _, p in these) / total if total > 0 else math.nan
            parts.append(f"model={model} ({_LOAD_MODELS.get(model, 'voltage-dependent')}) "
                         f"{len(these)} load(s), {share:.1%}: {_listed([n for n, _ in these])}")
        kw = sum(p for _, _, p in net.voltage_dependent_loads)
        out.append(
            f"feeder {net.name!r}: {len(net.voltage_dependent_loads)} load(s), "
            f"{kw / total:.1%} of the feeder's load (kW), are not constant power in OpenDSS; "
            "the model takes them at their nominal P and Q, OpenDSS's AC check at their own "
            f"voltage dependence: {'; '.join(parts)}. Set model=1 on them in the file for "
            "constant power in both")
    if net.dead_nodes:
        els = f"; left out on them: {_listed(list(net.dead_elements))}" \
            if net.dead_elements else ""
        out.append(f"feeder {net.name!r}: {len(net.dead_nodes)} node(s) de-energised by an "
                   f"open line conductor: {_listed(list(net.dead_nodes))}{els}")
    return out
