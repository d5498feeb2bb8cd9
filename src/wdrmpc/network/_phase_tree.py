"""Orienting an OpenDSS feeder from its source: the bus tree and each bus's phases.

:func:`orient` walks the :class:`~wdrmpc.network._opendss.DssCircuit`'s series elements
breadth first from the source bus, reports each loop and each element on a phase its bus
is not fed on, and maps every bus's OpenDSS nodes to the model's phase keys
``(phase, half)``. A line's conductor that is open (``Open Line.X 1 2``), and everything
on that phase behind it, is *de-energised*: left out, with the loads there
(:func:`~wdrmpc.network._threephase.build_phase_network` lists them).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np

from wdrmpc.errors import NetworkError
from wdrmpc.network._dss_elements import DssBranch
from wdrmpc.network._opendss import DssCircuit
from wdrmpc.network._validate import Problems

__all__ = ["Feed", "Key", "check_reached", "orient"]

Key = tuple[int, int]  # (phase 1..3, half 0..2)


@dataclass
class Feed:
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


def _trim_dead(br: DssBranch, rev: bool, phase_map: dict[int, Key], dead: set[int]
               ) -> tuple[DssBranch | None, set[int]]:
    """``br`` entered from a bus with de-energised nodes ``dead`` (behind an open
    conductor): a line's conductors on them left out (None: all were), a transformer on
    them only left out whole; and the nodes it leaves de-energised at its far bus (its
    own open conductors' too)."""
    here_i = 1 if rev else 0
    here, there = br.nodes[here_i], br.nodes[1 - here_i]
    child_dead = set(br.open_nodes[1 - here_i])
    lost = [i for i, n in enumerate(here) if n not in phase_map and n in dead]
    if not lost:
        return br, child_dead
    child_dead |= {there[i] for i in lost} if br.kind in ("line", "reactor") else set(there)
    if br.kind in ("line", "reactor"):
        keep = [i for i in range(len(here)) if i not in lost]
        if not keep:
            return None, child_dead
        nodes = (tuple(br.nodes[0][i] for i in keep), tuple(br.nodes[1][i] for i in keep))
        return dataclasses.replace(br, nodes=nodes, z_pu=br.z_pu[np.ix_(keep, keep)],
                                   ratio=br.ratio[keep]), child_dead
    if len(lost) < len(here):
        raise NetworkError(
            f"{br.name}: node(s) {sorted(here[i] for i in lost)} of its bus are de-energised "
            "by an open line conductor upstream; the model takes a transformer fed on all its "
            "phases or on none: close the conductor or open the transformer")
    return None, child_dead  # a transformer on de-energised phases only is de-energised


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


def orient(circuit: DssCircuit, out: Problems) -> tuple[
        list[str], dict[str, Feed], dict[str, dict[int, Key]], set[str], dict[str, set[int]]]:
    """The buses in breadth-first order, how each is fed, its OpenDSS node -> phase map,
    the broken buses (a feeding element reported, or below such a bus) and each bus's
    nodes de-energised by an open conductor upstream."""
    order, parent, feeding = _spanning_tree(circuit, out)
    maps: dict[str, dict[int, Key]] = {
        circuit.root_bus: {n: (n, 0) for n in circuit.root_nodes}
    }
    dead: dict[str, set[int]] = {circuit.root_bus: set()}
    feeds: dict[str, Feed] = {}
    broken: set[str] = set()
    for bus in order[1:]:
        up = parent[bus]
        feed = feeds[bus] = Feed(up, [], [], [], [], [])
        maps[bus] = {}
        dead[bus] = set()
        if up in broken:
            broken.add(bus)
            continue
        for element, rev in feeding[bus]:
            try:
                br, off = _trim_dead(element, rev, maps[up], dead[up])
                dead[bus] |= off
                if br is None:
                    continue
                above, ph, child_map, z, ratio = _map_phases(br, rev, maps[up], up)
            except NetworkError as exc:
                out.add(element.kind, "phases", (), str(exc))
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
        dead[bus] -= set(maps[bus])
    return order, feeds, maps, broken, dead


def check_reached(circuit: DssCircuit, maps: dict[str, dict[int, Key]], out: Problems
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
