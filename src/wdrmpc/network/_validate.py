"""Validation of a :class:`~wdrmpc.network.Network`'s arrays, every problem at once.

:func:`validate_network` runs one small check per input (bus numbers, parent array,
impedances, loads, bases, rated voltages, voltage-limited flags, shunts, then the tree
itself) and collects what each finds as a :class:`~wdrmpc.errors.ValidationProblem`
(element, field, bus numbers, message), the way power-grid-model's ``validate_input_data``
reports. It raises one :class:`~wdrmpc.errors.NetworkValidationError` listing them all,
or returns the checked arrays. A check whose input another check could not read (an
array of the wrong shape, a parent array that does not index the nodes) is skipped
instead of reporting follow-on problems. Only the bus numbers are read first: without
them no other problem could be named.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import NamedTuple, SupportsFloat, SupportsIndex, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wdrmpc.errors import NetworkValidationError, ValidationProblem

__all__ = ["Checked", "Problems", "breadth_first", "validate_network"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
T = TypeVar("T")


class Checked(NamedTuple):
    """The validated arrays of a network, with its children, breadth-first order and depth."""

    bus: IntArray
    parent: IntArray
    r: FloatArray
    x: FloatArray
    p_load: FloatArray
    q_load: FloatArray
    base_kv: float
    base_mva: float
    rated_kv: FloatArray
    voltage_limited: NDArray[np.bool_]
    g_shunt: FloatArray
    b_shunt: FloatArray
    children: tuple[IntArray, ...]
    order: IntArray
    depth: IntArray


class Problems:
    """The problems found so far, raised together as one
    :class:`~wdrmpc.errors.NetworkValidationError`.

    :func:`validate_network` and every reader (MATPOWER, pandapower, OpenDSS, the phase
    network) collect into one: :meth:`add` records a problem and the reading goes on,
    :meth:`raise_any` raises them all at the end, and :meth:`fatal` adds the problem that
    stops the reading (an unparseable file) and returns the error to raise, with every
    problem found before it.
    """

    def __init__(self, network: str) -> None:
        self.network = network
        self.found: list[ValidationProblem] = []

    def __len__(self) -> int:
        return len(self.found)

    def add(self, element: str, field: str, ids: Iterable[int], message: str) -> None:
        self.found.append(ValidationProblem(element, field, tuple(int(i) for i in ids),
                                            message))

    def extend(self, problems: Iterable[ValidationProblem]) -> None:
        self.found.extend(problems)

    def error(self) -> NetworkValidationError:
        return NetworkValidationError(self.found, network=self.network)

    def fatal(self, element: str, field: str, ids: Iterable[int], message: str
              ) -> NetworkValidationError:
        self.add(element, field, ids, message)
        return self.error()

    def raise_any(self) -> None:
        if self.found:
            raise self.error()


def validate_network(*, name: str, bus_ids: ArrayLike, parent: ArrayLike, r: ArrayLike,
                     x: ArrayLike, p_load: ArrayLike, q_load: ArrayLike, base_kv: object,
                     base_mva: object, rated_kv: ArrayLike | None,
                     voltage_limited: ArrayLike | None, g_shunt: ArrayLike | None,
                     b_shunt: ArrayLike | None) -> Checked:
    """Check a network's inputs (see :class:`~wdrmpc.network.Network`); the checked arrays.

    Raises
    ------
    NetworkValidationError
        Listing every problem found, each naming the buses or lines involved.
    """
    out = Problems(str(name))
    bus = _bus_ids(bus_ids, out)
    if bus is None:
        out.raise_any()
    assert bus is not None
    n = bus.size
    par = _parent(parent, bus, out)
    rr, xx = _impedances(r, x, bus, par, out)
    p = _finite_per_bus("p_load", p_load, bus, out)
    q = _finite_per_bus("q_load", q_load, bus, out)
    kv = _positive_scalar("base_kv", base_kv, out)
    mva = _positive_scalar("base_mva", base_mva, out)
    rated = _rated_kv(rated_kv, kv, bus, out)
    limited = _voltage_limited(voltage_limited, n, out)
    g = _finite_per_bus("g_shunt", np.zeros(n) if g_shunt is None else g_shunt, bus, out)
    b = _finite_per_bus("b_shunt", np.zeros(n) if b_shunt is None else b_shunt, bus, out)
    tree = None if par is None else _tree(par, bus, out)
    out.raise_any()
    return Checked(bus, _got(par), _got(rr), _got(xx), _got(p), _got(q), _got(kv),
                   _got(mva), _got(rated), _got(limited), _got(g), _got(b), *_got(tree))


def _got(value: T | None) -> T:
    """A checked value (a check returns None only after reporting a problem)."""
    assert value is not None
    return value


# ---------------------------------------------------------------------- the checks
def _bus_ids(values: ArrayLike, out: Problems) -> IntArray | None:
    """Bus numbers: a non-empty 1-D array of unique integers (None: not readable)."""
    raw = np.asarray(values)
    if raw.ndim != 1 or raw.size < 1:
        out.add("network", "bus_ids", (),
                f"bus_ids must be a non-empty 1-D array, got shape {raw.shape}")
        return None
    if not np.issubdtype(raw.dtype, np.integer):
        try:
            as_float = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            as_float = np.full(raw.shape, np.nan)
        if not np.all(np.isfinite(as_float)) or np.any(as_float != np.round(as_float)):
            out.add("network", "bus_ids", (), f"bus_ids must be integers, got {raw.tolist()}")
            return None
    bus = np.asarray(raw, dtype=np.int64)
    uniq, counts = np.unique(bus, return_counts=True)
    if np.any(counts > 1):
        repeated = uniq[counts > 1]
        out.add("bus", "bus_ids", repeated,
                f"bus numbers must be unique; repeated: {repeated.tolist()}")
    return bus


def _parent(values: ArrayLike, bus: IntArray, out: Problems) -> IntArray | None:
    """Parent node indices, ``-1`` at the root and in range elsewhere (None: not usable)."""
    n = bus.size
    raw = np.asarray(values)
    if raw.shape != (n,):
        out.add("network", "parent", (), f"parent must have shape ({n},), got {raw.shape}")
        return None
    try:
        par = np.asarray(raw, dtype=np.int64)
        integral = bool(np.all(par == raw))
    except (TypeError, ValueError, OverflowError):
        integral = False
    if not integral:
        out.add("network", "parent", (), "parent must hold integer node indices")
        return None
    usable = True
    if par[0] != -1:
        out.add("bus", "parent", bus[:1],
                f"node 0 (bus {bus[0]}) must be the root with parent -1, got parent {par[0]}")
        usable = False
    bad = np.flatnonzero((par[1:] < 0) | (par[1:] >= n)) + 1
    if bad.size:
        out.add("bus", "parent", bus[bad],
                "parent index out of range [0, n-1] (or a second root) for buses "
                f"{bus[bad].tolist()}: {par[bad].tolist()}")
        usable = False
    self_loop = np.flatnonzero(par[1:] == np.arange(1, n)) + 1  # node 0: the root check
    if self_loop.size:
        out.add("bus", "parent", bus[self_loop],
                f"buses {bus[self_loop].tolist()} are their own parent")
        usable = False
    return par if usable else None


def _vector(name: str, values: ArrayLike, n: int, out: Problems) -> FloatArray | None:
    """A numeric ``(n,)`` array (None: not numeric or another shape)."""
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        out.add("network", name, (), f"{name} must be numeric, got {values!r}")
        return None
    if a.shape != (n,):
        out.add("network", name, (),
                f"{name} must have shape ({n},) (one entry per node), got {a.shape}")
        return None
    return a


def _impedances(r_in: ArrayLike, x_in: ArrayLike, bus: IntArray, par: IntArray | None,
                out: Problems) -> tuple[FloatArray | None, FloatArray | None]:
    """Line resistance and reactance: 0 at the root, finite, >= 0, not both 0 on a line."""
    def line(k: int) -> str:
        if par is None:  # the parent array is itself at fault: name the fed bus
            return f"the line feeding bus {bus[k]}"
        return f"line {bus[par[k]]}-{bus[k]}"

    r = _vector("r", r_in, bus.size, out)
    x = _vector("x", x_in, bus.size, out)
    for nm, arr in (("r", r), ("x", x)):
        if arr is not None:
            _line_values(nm, arr, bus, line, out)
    if r is not None and x is not None:
        zero = np.flatnonzero((r[1:] == 0) & (x[1:] == 0)) + 1
        if zero.size:
            out.add("line", "r, x", bus[zero], "zero impedance (r = x = 0) on "
                    + ", ".join(line(int(k)) for k in zero) + "; merge the two buses instead")
    return r, x


def _line_values(nm: str, arr: FloatArray, bus: IntArray, line: Callable[[int], str],
                 out: Problems) -> None:
    """One impedance array: 0 at the root, finite and non-negative on every line."""
    if arr[0] != 0.0:
        out.add("bus", nm, bus[:1], f"{nm}[0] must be 0 (no line feeds the root), got {arr[0]}")
    nan = np.flatnonzero(~np.isfinite(arr[1:])) + 1
    if nan.size:
        out.add("line", nm, bus[nan],
                f"{nm} is not finite on " + ", ".join(line(int(k)) for k in nan))
    neg = np.flatnonzero(arr[1:] < 0) + 1
    if neg.size:
        out.add("line", nm, bus[neg], f"{nm} is negative on "
                + ", ".join(f"{line(int(k))} ({arr[k]:g})" for k in neg))


def _finite_per_bus(name: str, values: ArrayLike, bus: IntArray, out: Problems
                    ) -> FloatArray | None:
    """A finite numeric value per bus."""
    a = _vector(name, values, bus.size, out)
    if a is None:
        return None
    nan = np.flatnonzero(~np.isfinite(a))
    if nan.size:
        out.add("bus", name, bus[nan], f"{name} is not finite at buses {bus[nan].tolist()}")
    return a


def _positive_scalar(name: str, value: object, out: Problems) -> float | None:
    """A positive finite number."""
    try:
        v = (float(value) if isinstance(value, (SupportsFloat, SupportsIndex, str, bytes))
             else float("nan"))
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v > 0):
        out.add("network", name, (), f"{name} must be a positive number, got {value!r}")
        return None
    return v


def _rated_kv(values: ArrayLike | None, base_kv: float | None, bus: IntArray,
              out: Problems) -> FloatArray | None:
    """Rated voltage per node, kV, positive (default ``base_kv`` everywhere)."""
    if values is None:
        return None if base_kv is None else np.full(bus.size, base_kv)
    rated = _vector("rated_kv", values, bus.size, out)
    if rated is None:
        return None
    bad = np.flatnonzero(~(np.isfinite(rated) & (rated > 0)))
    if bad.size:
        out.add("bus", "rated_kv", bus[bad],
                f"rated_kv must be positive at buses {bus[bad].tolist()}")
    return rated


def _voltage_limited(values: ArrayLike | None, n: int, out: Problems
                     ) -> NDArray[np.bool_] | None:
    """Whether the voltage limits apply per node (default: every node but the root)."""
    if values is None:
        limited = np.ones(n, dtype=bool)
        limited[0] = False
        return limited
    limited = np.asarray(values, dtype=bool)
    if limited.shape != (n,):
        out.add("network", "voltage_limited", (),
                f"voltage_limited must have shape ({n},), got {limited.shape}")
        return None
    return limited


def _tree(par: IntArray, bus: IntArray, out: Problems
          ) -> tuple[tuple[IntArray, ...], IntArray, IntArray] | None:
    """Children, breadth-first order and depth; a problem naming the buses the root does
    not reach (on a loop, or below one)."""
    children, order, depth = breadth_first(par)
    if order.size == bus.size:
        return children, order, depth
    unreached = np.flatnonzero(depth < 0)
    cycle = _describe_cycle(par, int(unreached[0]), bus)
    out.add("bus", "parent", bus[unreached],
            f"the parent array is not a tree: buses {bus[unreached].tolist()} are not "
            f"connected to the root bus {bus[0]} (loop {cycle})")
    return None


def _describe_cycle(parent: IntArray, start: int, bus_ids: IntArray) -> str:
    seen: list[int] = []
    node = start
    while node not in seen:
        seen.append(node)
        node = int(parent[node])
    cycle = seen[seen.index(node) :]
    return "-".join(str(int(bus_ids[k])) for k in [*cycle, cycle[0]])


def breadth_first(parent: ArrayLike) -> tuple[tuple[IntArray, ...], IntArray, IntArray]:
    """Children (sorted, read-only), breadth-first order and depth of a parent array.

    ``parent[0] = -1`` is the root. The order holds the nodes reached from the root
    (every parent before its children); the depth is -1 at a node never reached (on a
    cycle, or below one): :func:`validate_network` reports those.
    """
    par = np.asarray(parent, dtype=np.int64)
    n = par.size
    order = np.argsort(par[1:], kind="stable") + 1
    starts = np.searchsorted(par[order], np.arange(n + 1))
    children = tuple(_readonly(np.sort(order[starts[k] : starts[k + 1]])) for k in range(n))
    depth = np.full(n, -1, dtype=np.int64)
    depth[0] = 0
    bfs = [0]
    head = 0
    while head < len(bfs):
        k = bfs[head]
        head += 1
        for c in children[k]:
            depth[c] = depth[k] + 1
            bfs.append(int(c))
    return children, np.asarray(bfs, dtype=np.int64), depth


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a
