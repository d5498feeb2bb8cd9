"""Build a radial :class:`Network` from buses and branches in per unit.

The readers (:mod:`wdrmpc.network._matpower` for MATPOWER cases,
:mod:`wdrmpc.network._pandapower` for pandapower nets and SimBench codes) turn
their input into a :class:`BranchSet`: bus numbers in node order (root first),
per-bus loads and rated voltages, and branches with per-unit impedances on one
power base. :func:`build_network` validates the branches, orients the tree from
the root by breadth-first search and returns the :class:`Network`. Every problem
names the reader's bus numbers; they are collected, with the ones the reader found,
into one :class:`~wdrmpc.errors.NetworkValidationError` (see
:class:`~wdrmpc.network._validate.Problems`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from wdrmpc.errors import NetworkValidationError
from wdrmpc.network._model import Network
from wdrmpc.network._validate import Problems

__all__ = ["Branch", "BranchSet", "build_network"]


@dataclass(frozen=True)
class Branch:
    """One branch between two buses (bus numbers), impedance in p.u.

    ``label`` names it in messages (e.g. ``"line 2-3"`` or ``"trafo 0 (bus 0-2)"``),
    ``where`` adds where it came from (e.g. ``"branch row 4"``).
    """

    from_bus: int
    to_bus: int
    r: float
    x: float
    label: str
    where: str = ""
    #: thermal rating (MVA); NaN unrated
    rating_mva: float = float("nan")


@dataclass(frozen=True)
class BranchSet:
    """What a reader hands to :func:`build_network`.

    ``bus_order`` lists the in-service buses in node order, the root first; the
    per-bus arrays follow that order. ``rated_kv`` is the rated voltage of each bus
    (None: all at ``base_kv``), ``voltage_limited`` whether the grid's voltage limits
    apply there (None: every bus but the root).
    """

    name: str
    source: str
    bus_order: list[int]
    branches: list[Branch]
    p_load: np.ndarray
    q_load: np.ndarray
    base_kv: float
    base_mva: float
    rated_kv: np.ndarray | None = None
    voltage_limited: np.ndarray | None = None
    g_shunt: np.ndarray | None = None
    b_shunt: np.ndarray | None = None


def _loop_path(par: dict[int, int], a: int, b: int) -> list[int]:
    """The loop closed by edge a-b: buses lca -> ... -> a, b -> ... (bus numbers)."""
    up_a = [a]
    while par[up_a[-1]] != -1:
        up_a.append(par[up_a[-1]])
    up_b = [b]
    seen = set(up_a)
    while up_b[-1] not in seen:
        up_b.append(par[up_b[-1]])
    lca = up_b[-1]
    # lca -> ... -> a, then b -> ... -> (child of lca)
    return up_a[: up_a.index(lca) + 1][::-1] + up_b[:-1]


def orient_tree(
    bus_order: list[int], root: int, edges: list[tuple[int, int, int]], source: str,
    out: Problems, fix_hint: str = "Open one branch (set its status to 0).",
    islands: bool = True,
) -> dict[int, tuple[int, int]] | None:
    """Orient edges from the root by BFS: returns ``{bus: (parent_bus, edge_index)}``.

    ``edges`` holds ``(from_bus, to_bus, edge_index)``, both ends in ``bus_order``. Each
    edge that closes a loop (a bus with two parents) is reported, naming the buses of the
    loop, and left out; buses the root does not reach (an island) are reported unless
    ``islands`` is False (the reader left out branches it could not place). None when a
    bus is not reached.
    """
    adj: dict[int, list[tuple[int, int]]] = {b: [] for b in bus_order}
    for f, t, k in edges:
        adj[f].append((t, k))
        adj[t].append((f, k))
    par: dict[int, int] = {root: -1}
    via: dict[int, int] = {root: -1}
    used: set[int] = set()
    queue = deque([root])
    while queue:
        u = queue.popleft()
        for w, k in adj[u]:
            if k in used:
                continue
            used.add(k)
            if w in par:
                loop = _loop_path(par, u, w)
                cyc = "-".join(str(b) for b in [*loop, loop[0]])
                out.add("bus", "parent", loop,
                        f"{source}: the network is not radial: bus {w} would have two parents "
                        f"(buses {par[w] if par[w] != -1 else '-'} and {u}); branches form a "
                        f"loop through buses {cyc}. {fix_hint}")
                continue
            par[w] = u
            via[w] = k
            queue.append(w)
    missing = [b for b in bus_order if b not in par]
    if missing:
        if islands:
            out.add("bus", "parent", missing,
                    f"{source}: buses {missing} are not connected to the root bus {root} "
                    "(an island); remove them or connect them")
        return None
    return {b: (par[b], via[b]) for b in bus_order}


def check_branches(branches: list[Branch], known: set[int], source: str, out: Problems
                   ) -> tuple[set[int], set[int]]:
    """Report unknown end buses, self-loops, NaN and zero or negative impedance.

    Returns the indices of the branches that cannot be placed in the tree (an end bus
    unknown, or both ends on one bus) and of those whose impedance is reported.
    """
    unplaced: set[int] = set()
    bad: set[int] = set()
    for k, br in enumerate(branches):
        where = f" ({br.where})" if br.where else ""
        ends = (br.from_bus, br.to_bus)
        for b in ends:
            if b not in known:
                out.add("line", "bus", ends,
                        f"{source}: {br.label}{where} ends at bus {b}, which is not an "
                        "in-service bus")
                unplaced.add(k)
        if br.from_bus == br.to_bus:
            out.add("line", "bus", ends, f"{source}: {br.label} connects a bus to itself")
            unplaced.add(k)
        if not (np.isfinite(br.r) and np.isfinite(br.x)):
            out.add("line", "r, x", ends,
                    f"{source}: {br.label} has a NaN resistance or reactance")
            bad.add(k)
        elif br.r < 0 or br.x < 0 or (br.r == 0 and br.x == 0):
            out.add("line", "r, x", ends,
                    f"{source}: {br.label} has zero or negative impedance "
                    f"(r = {br.r:g}, x = {br.x:g} p.u.)")
            bad.add(k)
        if br.rating_mva < 0 or np.isinf(br.rating_mva):
            out.add("line", "rating", ends,
                    f"{source}: {br.label}{where} has rating {br.rating_mva:g} MVA; a rating "
                    "is > 0 MVA (0 or NaN: unrated): fix it in the source (MATPOWER rateA, "
                    "pandapower max_i_ka or sn_mva)")
    return unplaced, bad


def build_network(
    bs: BranchSet, fix_hint: str = "Open one branch (set its status to 0).", *,
    problems: Problems | None = None, root_known: bool = True, complete: bool = True,
) -> Network:
    """Validate the branches, orient the tree from ``bus_order[0]`` and build the Network.

    ``problems`` holds what the reader found (default: none); the branch, tree and
    array checks add to it, and every problem is raised together. ``root_known`` False
    (the reader found no usable root) skips the tree; ``complete`` False (the reader left
    out branches it could not place) skips the island check, whose buses could be fed
    by those branches.

    Raises
    ------
    NetworkValidationError
        Listing every problem: the reader's, then the branches', the tree's and the
        arrays' (:func:`~wdrmpc.network._validate.validate_network`).
    """
    out = problems if problems is not None else Problems(bs.name)
    unplaced, bad = check_branches(bs.branches, set(bs.bus_order), bs.source, out)
    if not root_known:
        out.raise_any()
    root = bs.bus_order[0]
    edges = [(br.from_bus, br.to_bus, k) for k, br in enumerate(bs.branches)
             if k not in unplaced]
    tree = orient_tree(bs.bus_order, root, edges, bs.source, out, fix_hint,
                       islands=complete and not unplaced)
    if tree is None:
        out.raise_any()
    assert tree is not None
    node_of = {b: i for i, b in enumerate(bs.bus_order)}
    n = len(bs.bus_order)
    parent = np.full(n, -1, dtype=np.int64)
    r_node = np.zeros(n)
    x_node = np.zeros(n)
    rating = np.full(n, np.nan)
    for j, b in enumerate(bs.bus_order[1:], start=1):
        parent_bus, k = tree[b]
        parent[j] = node_of[parent_bus]
        s_k = bs.branches[k].rating_mva  # a bad one is reported above, not again here
        rating[j] = s_k if s_k >= 0 and np.isfinite(s_k) else np.nan
        # a branch already reported keeps its place, not its values (no second report)
        r_node[j], x_node[j] = (1.0, 1.0) if k in bad else (bs.branches[k].r,
                                                             bs.branches[k].x)
    try:
        network = Network.from_arrays(
            bus_ids=np.asarray(bs.bus_order, dtype=np.int64),
            parent=parent,
            r=r_node,
            x=x_node,
            p_load=bs.p_load,
            q_load=bs.q_load,
            base_kv=bs.base_kv,
            base_mva=bs.base_mva,
            name=bs.name,
            rated_kv=bs.rated_kv,
            voltage_limited=bs.voltage_limited,
            g_shunt=bs.g_shunt,
            b_shunt=bs.b_shunt,
            rating_mva=rating,
        )
    except NetworkValidationError as exc:
        out.extend(exc.problems)
        raise out.error() from None
    out.raise_any()
    return network
