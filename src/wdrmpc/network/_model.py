"""The :class:`Network` value: a validated radial distribution network.

The network is a rooted tree. Node 0 is the root (the substation / slack bus);
every other node ``j`` has exactly one parent ``parent[j]`` and is fed by the
line called *line j*, whose per-unit resistance and reactance are ``r[j]`` and
``x[j]``.  All arrays are read-only; derived structures (children, topological
order, path matrix) are computed once in ``__post_init__``, after
:func:`~wdrmpc.network._validate.validate_network` has checked the inputs (every
problem reported together).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wdrmpc.errors import NetworkError
from wdrmpc.network._validate import Problems, breadth_first, validate_network

__all__ = ["Network", "breadth_first", "cumulative_impedance", "path_matrix_from_parent"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _ratings(net: Network) -> np.ndarray:
    """The checked per-node branch ratings (MVA; NaN unrated, 0 read as unrated); a
    negative, infinite or misshapen rating is a :class:`NetworkValidationError` naming
    the branch."""
    n = int(np.asarray(net.bus_ids).size)
    if net.rating_mva is None:
        return np.full(n, np.nan)
    out = Problems(str(net.name))
    s = np.array(net.rating_mva, dtype=float).reshape(-1)
    if s.size != n:
        raise out.fatal("line", "rating_mva", (), f"rating_mva has {s.size} entries; the "
                        f"network has {n} nodes (one rating per branch, by its child node)")
    for j in range(1, n):
        if s[j] < 0 or np.isinf(s[j]):
            bus, par = int(net.bus_ids[j]), int(net.bus_ids[int(net.parent[j])])
            out.add("line", "rating_mva", (par, bus),
                    f"the branch {par}-{bus} (feeding bus {bus}) has rating {s[j]:g} MVA; "
                    "a rating is > 0 MVA (0 or NaN: unrated): fix the source's rating "
                    "(rateA, max_i_ka, sn_mva)")
    out.raise_any()
    s[0] = np.nan
    s[s == 0] = np.nan
    return s


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Network:
    """A radial (tree) distribution network in per unit.

    Parameters
    ----------
    name : str
        A label, e.g. the MATPOWER case name.
    bus_ids : numpy.ndarray of int, shape (n,)
        The case's bus numbers; node ``k`` is bus ``bus_ids[k]``.
    parent : numpy.ndarray of int, shape (n,)
        Parent node index of each node; ``parent[0] == -1`` (node 0 is the root,
        the reference/slack bus).
    r, x : numpy.ndarray of float, shape (n,)
        Per-unit resistance and reactance of the line feeding each node
        (``r[0] == x[0] == 0``). Base impedance: :attr:`z_base_ohm`.
    p_load, q_load : numpy.ndarray of float, shape (n,)
        Active load in MW and reactive load in MVAr per node (consumption positive).
    base_kv : float
        Base (line-to-line) voltage in kV.
    base_mva : float
        Three-phase power base in MVA.
    rated_kv : numpy.ndarray of float, shape (n,), optional
        Rated (line-to-line) voltage of each node in kV, for networks with several
        voltage levels (a pandapower net with transformers). Impedances stay in p.u.
        on one power base, each node's voltage in p.u. of its own rated voltage.
        Default: ``base_kv`` everywhere.
    voltage_limited : numpy.ndarray of bool, shape (n,), optional
        Whether the grid's voltage limits apply at each node. Default: every node
        but the root. The pandapower reader leaves out the nodes at the root's
        (transmission) voltage level.
    g_shunt, b_shunt : numpy.ndarray of float, shape (n,), optional
        Shunt conductance and susceptance to ground at each node, p.u. on
        ``base_mva`` (``b > 0`` capacitive: line charging; ``b < 0`` inductive:
        transformer magnetising). Default 0. Only :func:`ac_power_flow` models them;
        LinDistFlow (and the MPC built on it) neglects them, see docs/network.md.
    rating_mva : numpy.ndarray of float, shape (n,), optional
        Thermal rating (apparent power, MVA) of the branch feeding each node, NaN where
        the branch is unrated (entry 0, the root, is NaN). Read from MATPOWER's
        ``rateA`` (0: unrated), pandapower's line ``max_i_ka`` (``sqrt(3) vn_kv
        max_i_ka``) and transformer ``sn_mva``; the ``thermal`` constraint family limits
        the rated branches (docs/network.md). A rating of 0 is read as unrated; a
        negative one is an input error naming the branch. Default: every branch unrated.

    Notes
    -----
    Use :meth:`from_arrays` (or :func:`wdrmpc.network.load_network`) to build one;
    the constructor validates the same way. Instances are immutable and compare
    by identity (``eq=False``) so they can key caches.
    """

    name: str
    bus_ids: IntArray
    parent: IntArray
    r: FloatArray
    x: FloatArray
    p_load: FloatArray
    q_load: FloatArray
    base_kv: float
    base_mva: float
    rated_kv: FloatArray | None = None
    voltage_limited: NDArray[np.bool_] | None = None
    g_shunt: FloatArray | None = None
    b_shunt: FloatArray | None = None
    rating_mva: FloatArray | None = None
    _children: tuple[IntArray, ...] = field(init=False, repr=False)
    _depth_order: IntArray = field(init=False, repr=False)
    _depth: IntArray = field(init=False, repr=False)
    _path: FloatArray | None = field(init=False, repr=False)
    _path_sparse: Any = field(init=False, repr=False)
    _index: dict[int, int] = field(init=False, repr=False)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_arrays(
        cls,
        bus_ids: ArrayLike,
        parent: ArrayLike,
        r: ArrayLike,
        x: ArrayLike,
        p_load: ArrayLike,
        q_load: ArrayLike,
        base_kv: float,
        base_mva: float,
        name: str = "custom",
        rated_kv: ArrayLike | None = None,
        voltage_limited: ArrayLike | None = None,
        g_shunt: ArrayLike | None = None,
        b_shunt: ArrayLike | None = None,
        rating_mva: ArrayLike | None = None,
    ) -> Network:
        """Build and validate a network from per-node arrays.

        Parameters
        ----------
        bus_ids : array_like of int, shape (n,)
            Unique bus numbers (labels used in messages and by :meth:`node_index`).
        parent : array_like of int, shape (n,)
            Parent node *index* (not bus number) of each node; ``parent[0] = -1``.
        r, x : array_like of float, shape (n,)
            Per-unit resistance / reactance of the line feeding each node; entry 0
            must be 0. Each line needs ``r >= 0``, ``x >= 0`` and ``r + x > 0``.
        p_load, q_load : array_like of float, shape (n,)
            Loads in MW and MVAr.
        base_kv, base_mva : float
            Voltage base (kV) and power base (MVA), both > 0.
        name : str, optional
            A label.
        rated_kv : array_like of float, shape (n,), optional
            Rated voltage per node, kV (default ``base_kv`` everywhere).
        voltage_limited : array_like of bool, shape (n,), optional
            Nodes where the voltage limits apply (default: all but the root).
        g_shunt, b_shunt : array_like of float, shape (n,), optional
            Shunt admittance to ground per node, p.u. (default 0).
        rating_mva : array_like of float, shape (n,), optional
            Thermal rating (MVA) of the branch feeding each node; NaN or 0: unrated
            (default: every branch unrated).

        Returns
        -------
        Network

        Raises
        ------
        NetworkValidationError
            (a :class:`~wdrmpc.errors.NetworkError`) if the arrays do not describe a
            tree rooted at node 0 or hold invalid values: every problem found, each
            naming the buses or lines involved, in ``problems`` and in the message.

        Examples
        --------
        >>> net = Network.from_arrays([1, 2, 3], [-1, 0, 1], [0, 0.01, 0.02],
        ...                           [0, 0.01, 0.01], [0, 0.1, 0.2], [0, 0.05, 0.1],
        ...                           base_kv=12.66, base_mva=1.0)
        >>> net.n_nodes
        3
        """
        # the fields are arrays; __post_init__ validates them (every problem together)
        def opt(a: ArrayLike | None) -> np.ndarray | None:
            return None if a is None else np.asarray(a)

        return cls(name=name, bus_ids=np.asarray(bus_ids), parent=np.asarray(parent),
                   r=np.asarray(r), x=np.asarray(x), p_load=np.asarray(p_load),
                   q_load=np.asarray(q_load), base_kv=base_kv, base_mva=base_mva,
                   rated_kv=opt(rated_kv), voltage_limited=opt(voltage_limited),
                   g_shunt=opt(g_shunt), b_shunt=opt(b_shunt), rating_mva=opt(rating_mva))

    def __post_init__(self) -> None:
        ok = validate_network(
            name=self.name, bus_ids=self.bus_ids, parent=self.parent, r=self.r, x=self.x,
            p_load=self.p_load, q_load=self.q_load, base_kv=self.base_kv,
            base_mva=self.base_mva, rated_kv=self.rated_kv,
            voltage_limited=self.voltage_limited, g_shunt=self.g_shunt, b_shunt=self.b_shunt)
        setattr_ = object.__setattr__
        setattr_(self, "name", str(self.name))
        for attr, value in (("bus_ids", ok.bus), ("parent", ok.parent), ("r", ok.r),
                            ("x", ok.x), ("p_load", ok.p_load), ("q_load", ok.q_load),
                            ("rated_kv", ok.rated_kv), ("voltage_limited", ok.voltage_limited),
                            ("g_shunt", ok.g_shunt), ("b_shunt", ok.b_shunt),
                            ("_depth_order", ok.order), ("_depth", ok.depth)):
            setattr_(self, attr, _readonly(value))
        setattr_(self, "rating_mva", _readonly(_ratings(self)))
        setattr_(self, "base_kv", ok.base_kv)
        setattr_(self, "base_mva", ok.base_mva)
        setattr_(self, "_children", ok.children)
        setattr_(self, "_path", None)
        setattr_(self, "_path_sparse", None)
        setattr_(self, "_index", {int(b): k for k, b in enumerate(ok.bus)})

    @property
    def rated(self) -> bool:
        """Whether any branch has a thermal rating (:attr:`rating_mva`)."""
        return bool(np.isfinite(np.asarray(self.rating_mva)).any())

    def linear_load_limit(self) -> tuple[float, int] | None:
        """The load scale at which the linear model's linearisation point leaves it (None:
        LinDistFlow is linearised at 1 p.u., at every load; see
        :meth:`PhaseNetwork.linear_load_limit`)."""
        return None

    @property
    def operable_controls(self) -> bool:
        """Whether the network has controls a power flow can operate hour by hour
        (``grid.regulators = "operate"``): a case has none."""
        return False

    # ------------------------------------------------------------ properties
    @property
    def n_nodes(self) -> int:
        """Number of nodes (buses), root included."""
        return int(self.bus_ids.size)

    @property
    def bus_names(self) -> None:
        """A case numbers its buses (a three-phase feeder names them:
        :attr:`PhaseNetwork.bus_names`); a device's bus is one of :attr:`bus_ids`."""
        return None

    @property
    def n_lines(self) -> int:
        """Number of lines, ``n_nodes - 1``."""
        return self.n_nodes - 1

    @property
    def z_base_ohm(self) -> float:
        """Base impedance in ohm: ``(base_kv * 1e3)**2 / (base_mva * 1e6)``."""
        return (self.base_kv * 1e3) ** 2 / (self.base_mva * 1e6)

    @property
    def children(self) -> tuple[IntArray, ...]:
        """Children node indices of each node (sorted, read-only int arrays)."""
        return self._children

    @property
    def depth_order(self) -> IntArray:
        """Breadth-first node order from the root: every parent precedes its children."""
        return self._depth_order

    @property
    def depth(self) -> IntArray:
        """Number of lines between the root and each node (root 0)."""
        return self._depth

    @property
    def z_base_node_ohm(self) -> FloatArray:
        """Base impedance at each node's rated voltage, ohm: ``rated_kv**2 / base_mva``."""
        assert self.rated_kv is not None
        return (self.rated_kv * 1e3) ** 2 / (self.base_mva * 1e6)

    @property
    def r_ohm(self) -> FloatArray:
        """Line resistance in ohm at the fed node's rated voltage (entry 0 is 0)."""
        return self.r * self.z_base_node_ohm

    @property
    def x_ohm(self) -> FloatArray:
        """Line reactance in ohm at the fed node's rated voltage (entry 0 is 0)."""
        return self.x * self.z_base_node_ohm

    # --------------------------------------------------------------- methods
    def path_matrix(self) -> FloatArray:
        """Path matrix ``B`` of shape ``(n-1, n)``.

        Row ``l-1`` is line ``l`` (the line feeding node ``l``);
        ``B[l-1, j] = 1`` when line ``l`` lies on the path from the root to node
        ``j``, else 0. Column 0 (the root) is zero. The array is read-only
        (cached); copy it to modify. It is dense, ``8 n^2`` bytes (240 MB for 5,477
        nodes): the library itself only uses :meth:`path_matrix_sparse` and
        :meth:`voltage_sensitivity_to`.
        """
        if self._path is None:
            object.__setattr__(self, "_path", _readonly(self.path_matrix_sparse().toarray()))
        assert self._path is not None
        return self._path

    def path_matrix_sparse(self) -> Any:
        """:meth:`path_matrix` as a read-only ``scipy.sparse.csr_array`` (cached).

        Its ``sum(depth)`` nonzeros are the lines on each node's path to the root.
        """
        if self._path_sparse is None:
            object.__setattr__(self, "_path_sparse", path_matrix_from_parent(self.parent))
        return self._path_sparse

    def node_index(self, bus_id: int) -> int:
        """Node index of a case bus number.

        Raises
        ------
        NetworkError
            If the bus is not in this network.
        """
        try:
            return self._index[int(bus_id)]
        except (KeyError, TypeError, ValueError):
            lo, hi = int(self.bus_ids.min()), int(self.bus_ids.max())
            raise NetworkError(
                f"bus {bus_id!r} is not in network {self.name!r}; its {self.n_nodes} buses "
                f"are numbered {lo}..{hi}" + ("" if hi - lo + 1 == self.n_nodes else " (with gaps)")
            ) from None

    def node_indices(self, bus_ids: Sequence[int] | ArrayLike) -> IntArray:
        """Node indices of several case bus numbers (see :meth:`node_index`)."""
        return np.asarray(
            [self.node_index(b) for b in np.asarray(bus_ids).ravel().tolist()], dtype=np.int64
        )

    def voltage_sensitivity(self, v0: float = 1.0) -> tuple[FloatArray, FloatArray]:
        """LinDistFlow voltage sensitivities to nodal injections.

        Parameters
        ----------
        v0 : float, optional
            Root voltage (p.u.) the linearisation is taken around.

        Returns
        -------
        m_r, m_x : numpy.ndarray, shape (n, n)
            ``V = v0 + m_r @ p_mw + m_x @ q_mvar`` for net injections ``p_mw`` (MW)
            and ``q_mvar`` (MVAr), injections positive. Units: p.u. voltage per MW
            and per MVAr. ``m_r = B^T diag(r) B / (v0 * base_mva)``; row and column
            0 are zero. Fresh (writable) arrays.
        """
        v0 = _check_v0(v0)
        return self.voltage_sensitivity_to(np.arange(self.n_nodes), v0)

    def voltage_sensitivity_to(self, nodes: ArrayLike, v0: float = 1.0
                               ) -> tuple[FloatArray, FloatArray]:
        """The columns ``nodes`` of :meth:`voltage_sensitivity`, without the ``n x n`` matrix.

        On a tree ``M[k, j] = R(lca(k, j)) / (v0 S_base)``, the resistance from the root
        to the deepest common ancestor of ``k`` and ``j`` (likewise with ``x``). Each
        column is one pass down the tree, level by level: ``O(n)`` work and memory per
        column instead of the ``O(n^2)`` dense product ``B^T R B``.

        Parameters
        ----------
        nodes : array_like of int, shape (C,)
            Node indices (not bus numbers), repeats allowed.
        v0 : float, optional
            Root voltage (p.u.).

        Returns
        -------
        m_r, m_x : numpy.ndarray, shape (n, C)
            ``m_r[k, c] = dV_k / dp_{nodes[c]}`` (p.u. per MW), ``m_x`` per MVAr.
        """
        v0 = _check_v0(v0)
        cols = np.asarray(nodes, dtype=np.int64).reshape(-1)
        n = self.n_nodes
        if cols.size and (cols.min() < 0 or cols.max() >= n):
            raise NetworkError(f"node indices must lie in [0, {n - 1}], got {cols.tolist()}")
        cum_r, cum_x = self._cumulative_impedance()
        # on_path[k, c]: k is an ancestor of (or equal to) nodes[c]
        tin, tout = self._euler()
        on_path = (tin[:, None] <= tin[cols][None, :]) & (tin[cols][None, :] < tout[:, None])
        lca_r = np.zeros((n, cols.size))
        lca_x = np.zeros((n, cols.size))
        order = self._depth_order
        depth = self._depth
        # nodes grouped by depth, in BFS order: each level reads its parents' finished rows
        bounds = np.searchsorted(depth[order], np.arange(1, int(depth.max(initial=0)) + 2))
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            lev = order[lo:hi]
            par = self.parent[lev]
            mask = on_path[lev]
            lca_r[lev] = np.where(mask, cum_r[lev][:, None], lca_r[par])
            lca_x[lev] = np.where(mask, cum_x[lev][:, None], lca_x[par])
        scale = 1.0 / (v0 * self.base_mva)
        return lca_r * scale, lca_x * scale

    def _cumulative_impedance(self) -> tuple[FloatArray, FloatArray]:
        """Resistance and reactance (p.u.) of each node's path to the root."""
        return cumulative_impedance(self.parent, self.r, self.x, self._depth_order)

    def _euler(self) -> tuple[IntArray, IntArray]:
        """Preorder entry index and subtree end of each node (``k`` is an ancestor of ``j``
        iff ``tin[k] <= tin[j] < tout[k]``)."""
        n = self.n_nodes
        tin = np.zeros(n, dtype=np.int64)
        size = np.ones(n, dtype=np.int64)
        for j in self._depth_order[::-1][:-1]:
            size[self.parent[j]] += size[j]
        stack = [0]
        t = 0
        while stack:
            k = stack.pop()
            tin[k] = t
            t += 1
            stack.extend(int(c) for c in self._children[k][::-1])
        return tin, tin + size

    def shunt_injections(self, v0: float = 1.0) -> tuple[FloatArray, FloatArray]:
        """Shunt power at ``v0`` as constant net injections ``(p_mw, q_mvar)``, each ``(n,)``.

        ``p = -g_shunt v0^2 base_mva`` (conductance consumes), ``q = b_shunt v0^2
        base_mva`` (line charging injects). This is how LinDistFlow and the MPC take
        shunts into account (first order: the AC power flow scales them with ``V^2``).
        All zero for MATPOWER cases. Fresh arrays; entry 0 (the root) is irrelevant.
        """
        v0 = _check_v0(v0)
        assert self.g_shunt is not None
        assert self.b_shunt is not None
        s = v0 * v0 * self.base_mva
        return -np.asarray(self.g_shunt) * s, np.asarray(self.b_shunt) * s

    def with_loads(self, p_load: ArrayLike, q_load: ArrayLike, name: str | None = None) -> Network:
        """Return a copy with other loads (MW, MVAr); the topology is unchanged."""
        return Network.from_arrays(
            self.bus_ids,
            self.parent,
            self.r,
            self.x,
            p_load,
            q_load,
            self.base_kv,
            self.base_mva,
            name=self.name if name is None else name,
            rated_kv=self.rated_kv,
            voltage_limited=self.voltage_limited,
            g_shunt=self.g_shunt,
            b_shunt=self.b_shunt,
        )

    def __repr__(self) -> str:
        return (
            f"Network(name={self.name!r}, n_nodes={self.n_nodes}, base_kv={self.base_kv:g}, "
            f"base_mva={self.base_mva:g}, p_load_total_mw={float(self.p_load.sum()):.6g})"
        )

    def __reduce__(self) -> tuple[Any, ...]:
        return (
            _rebuild,
            (
                self.name,
                self.bus_ids,
                self.parent,
                self.r,
                self.x,
                self.p_load,
                self.q_load,
                self.base_kv,
                self.base_mva,
                self.rated_kv,
                self.voltage_limited,
                self.g_shunt,
                self.b_shunt,
            ),
        )


def cumulative_impedance(parent: ArrayLike, r: ArrayLike, x: ArrayLike, order: ArrayLike
                         ) -> tuple[FloatArray, FloatArray]:
    """Resistance and reactance (p.u.) of each node's path to the root, given a
    breadth-first ``order`` (:func:`breadth_first`)."""
    par = np.asarray(parent, dtype=np.int64)
    rr = np.asarray(r, dtype=float)
    xx = np.asarray(x, dtype=float)
    cum_r = np.zeros(par.size)
    cum_x = np.zeros(par.size)
    for j in np.asarray(order)[1:]:
        p = par[j]
        cum_r[j] = cum_r[p] + rr[j]
        cum_x[j] = cum_x[p] + xx[j]
    return cum_r, cum_x


def path_matrix_from_parent(parent: ArrayLike) -> Any:
    """Sparse path matrix ``B`` (``(n-1, n)`` ``csr_array``, read-only) of a tree given by
    its parent array (``parent[0] = -1``, a valid tree: see :class:`Network`).

    ``B[l-1, j] = 1`` when line ``l`` (feeding node ``l``) lies on the path from the root
    to node ``j``; ``sum(depth)`` nonzeros, built by walking all nodes up one level at a
    time.
    """
    import scipy.sparse as sp

    par = np.asarray(parent, dtype=np.int64)
    n = par.size
    rows = [np.zeros(0, dtype=np.int64)]
    cols = [np.zeros(0, dtype=np.int64)]
    node = np.arange(1, n)
    cur = node.copy()
    while cur.size:
        rows.append(cur - 1)
        cols.append(node)
        up = par[cur]
        keep = up > 0
        cur, node = up[keep], node[keep]
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    b = sp.csr_array((np.ones(r.size), (r, c)), shape=(n - 1, n))
    b.sort_indices()
    for a in (b.data, b.indices, b.indptr):
        a.setflags(write=False)
    return b


def _rebuild(name: str, *arrays: Any) -> Network:
    bus_ids, parent, r, x, p_load, q_load, base_kv, base_mva, *extra = arrays
    rated_kv, limited, g_sh, b_sh = (extra + [None] * 4)[:4]
    return Network.from_arrays(bus_ids, parent, r, x, p_load, q_load, base_kv, base_mva,
                               name=name, rated_kv=rated_kv, voltage_limited=limited,
                               g_shunt=g_sh, b_shunt=b_sh)


def _check_v0(v0: float) -> float:
    try:
        v = float(v0)
    except (TypeError, ValueError) as exc:
        raise NetworkError(f"v0 must be a positive number (p.u.), got {v0!r}") from exc
    if not (np.isfinite(v) and v > 0):
        raise NetworkError(f"v0 must be a positive number (p.u.), got {v0!r}")
    return v
