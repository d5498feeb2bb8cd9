"""Full AC power flow of a :class:`Network` with power-grid-model.

This is the independent check of LinDistFlow that FORMULATION section 1 asks
for. The static power-grid-model input (nodes, lines, source, one ``sym_load``
per non-root node) is built once per network and cached; a batch of scenarios
is passed as a columnar update of ``sym_load.p_specified``/``q_specified``.
"""

from __future__ import annotations

import threading as _threading
import weakref
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wdrmpc.errors import WdrmpcError
from wdrmpc.network._lindistflow import _check_pair
from wdrmpc.network._model import Network, _check_v0

__all__ = ["ac_power_flow"]

#: Short-circuit power of the source (VA): practically an ideal voltage source.
SOURCE_SK_VA = 1e18
#: Rated current of every line (A); only enters power-grid-model's loading output.
LINE_I_N_A = 1e6

_CACHE: weakref.WeakKeyDictionary[Network, dict[float, tuple[Any, _threading.Lock]]] = (
    weakref.WeakKeyDictionary()
)
_LOCK = _threading.Lock()


def _build_model(network: Network, v0: float) -> Any:
    from power_grid_model import ComponentType, DatasetType, PowerGridModel, initialize_array

    n = network.n_nodes
    m = n - 1
    node = initialize_array(DatasetType.input, ComponentType.node, n)
    node["id"] = np.arange(n)
    node["u_rated"] = network.base_kv * 1e3

    line = initialize_array(DatasetType.input, ComponentType.line, m)
    line["id"] = n + np.arange(m)
    line["from_node"] = network.parent[1:]
    line["to_node"] = np.arange(1, n)
    line["from_status"] = 1
    line["to_status"] = 1
    line["r1"] = network.r[1:] * network.z_base_ohm
    line["x1"] = network.x[1:] * network.z_base_ohm
    line["c1"] = 0.0
    line["tan1"] = 0.0
    line["i_n"] = LINE_I_N_A

    source = initialize_array(DatasetType.input, ComponentType.source, 1)
    source["id"] = n + m
    source["node"] = 0
    source["status"] = 1
    source["u_ref"] = v0
    source["sk"] = SOURCE_SK_VA

    load = initialize_array(DatasetType.input, ComponentType.sym_load, m)
    load["id"] = n + m + 1 + np.arange(m)
    load["node"] = np.arange(1, n)
    load["status"] = 1
    load["type"] = 0  # constant power
    load["p_specified"] = 0.0
    load["q_specified"] = 0.0
    data = {
        ComponentType.node: node,
        ComponentType.line: line,
        ComponentType.source: source,
        ComponentType.sym_load: load,
    }
    g_sh = np.asarray(network.g_shunt)
    b_sh = np.asarray(network.b_shunt)
    at = np.flatnonzero((g_sh != 0) | (b_sh != 0))
    if at.size:
        # shunt admittance to ground (line charging, transformer magnetising): p.u. -> S
        shunt = initialize_array(DatasetType.input, ComponentType.shunt, at.size)
        shunt["id"] = n + m + 1 + m + np.arange(at.size)
        shunt["node"] = at
        shunt["status"] = 1
        shunt["g1"] = g_sh[at] / network.z_base_ohm
        shunt["b1"] = b_sh[at] / network.z_base_ohm
        shunt["g0"] = 0.0
        shunt["b0"] = 0.0
        data[ComponentType.shunt] = shunt
    return PowerGridModel(data)


def _model_for(network: Network, v0: float) -> tuple[Any, _threading.Lock]:
    """The cached model and its lock (a model keeps per-call state: ``batch_error``)."""
    with _LOCK:
        per_v0 = _CACHE.setdefault(network, {})
        entry = per_v0.get(v0)
        if entry is None:
            entry = (_build_model(network, v0), _threading.Lock())
            per_v0[v0] = entry
        return entry


@overload
def ac_power_flow(network: Network, p_inj_mw: ArrayLike, q_inj_mvar: ArrayLike,
                  v0: float = ..., *, threading: int = ..., method: str = ...,
                  tolerance: float = ..., on_divergence: str = ...,
                  branch_flows: Literal[False] = ...) -> NDArray[np.float64]: ...
@overload
def ac_power_flow(network: Network, p_inj_mw: ArrayLike, q_inj_mvar: ArrayLike,
                  v0: float = ..., *, threading: int = ..., method: str = ...,
                  tolerance: float = ..., on_divergence: str = ...,
                  branch_flows: Literal[True]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
def ac_power_flow(
    network: Network,
    p_inj_mw: ArrayLike,
    q_inj_mvar: ArrayLike,
    v0: float = 1.0,
    *,
    threading: int = 0,
    method: str = "iterative_current",
    tolerance: float = 1e-10,
    on_divergence: str = "raise",
    branch_flows: bool = False,
) -> Any:
    """Voltage magnitudes (and with ``branch_flows`` the branches' apparent power) by a
    full (balanced) AC power flow.

    Model (power-grid-model): a source at node 0 with ``u_ref = v0`` and
    short-circuit power ``1e18`` VA (an ideal slack), one line per non-root
    node with ``r1 = r * z_base_ohm``, ``x1 = x * z_base_ohm`` (``c1 = tan1 = 0``),
    nodes rated ``base_kv``, and each node's net injection as a constant-power
    ``sym_load`` with ``p_specified = -p_inj_mw * 1e6`` W and
    ``q_specified = -q_inj_mvar * 1e6`` var (power-grid-model counts load
    consumption positive). Losses are included, unlike LinDistFlow, and so are
    the network's shunts (``g_shunt``, ``b_shunt``: line charging and transformer
    magnetising of pandapower nets; zero for MATPOWER cases) as power-grid-model
    ``shunt`` components.

    Parameters
    ----------
    network : Network
        The radial network.
    p_inj_mw, q_inj_mvar : array_like, shape (n,) or (S, n)
        Net injections (MW, MVAr), injection positive; entry 0 ignored.
        A 2-D input is solved as one power-grid-model batch of ``S`` scenarios.
    v0 : float, optional
        Root voltage magnitude (p.u.).
    threading : int, optional
        power-grid-model batch threading: ``-1`` sequential, ``0`` one thread per
        hardware core (default), ``k > 0`` that many threads.
    method : str, optional
        power-grid-model calculation method: ``"iterative_current"`` (default;
        reuses one matrix factorisation across a batch, the fastest here) or
        ``"newton_raphson"``. If the default does not converge the call is
        retried once with Newton-Raphson before it counts as diverged.
    tolerance : float, optional
        Convergence tolerance on the voltage (p.u.).
    on_divergence : {"raise", "nan"}, optional
        If a scenario does not converge: raise :class:`~wdrmpc.errors.WdrmpcError`
        (default), or return NaN voltages for that scenario.
    branch_flows : bool, optional
        Also return each branch's apparent power (MVA), the larger of power-grid-model's
        line ``s_from`` and ``s_to`` (the ends differ by the line's losses), indexed by
        the node the branch feeds (entry 0 is 0; NaN where the flow diverged).

    Returns
    -------
    numpy.ndarray, shape (n,) or (S, n)
        Voltage magnitudes (p.u.); entry 0 equals ``v0``. With ``branch_flows`` a pair
        ``(v, s_mva)`` of that shape each.

    Raises
    ------
    DataError
        Bad injection shapes or values.
    WdrmpcError
        The power flow diverged (``on_divergence="raise"``).

    Examples
    --------
    >>> from wdrmpc.network import load_network
    >>> net = load_network("case38si")
    >>> v = ac_power_flow(net, -net.p_load, -net.q_load)
    >>> bool(0.9 < v.min() < 0.92)
    True
    """
    v0 = _check_v0(v0)
    if on_divergence not in ("raise", "nan"):
        raise ValueError(f"on_divergence must be 'raise' or 'nan', got {on_divergence!r}")
    p, q = _check_pair(network, p_inj_mw, q_inj_mvar)
    single = p.ndim == 1
    p2 = np.atleast_2d(p)
    q2 = np.atleast_2d(q)
    n_scen = p2.shape[0]
    if n_scen == 0:
        empty = np.empty((0, network.n_nodes))
        return (empty, empty.copy()) if branch_flows else empty

    from power_grid_model import ComponentType

    model, model_lock = _model_for(network, v0)
    update = {
        ComponentType.sym_load: {
            "p_specified": np.ascontiguousarray(p2[:, 1:]) * -1e6,
            "q_specified": np.ascontiguousarray(q2[:, 1:]) * -1e6,
        }
    }
    with model_lock:
        return _solve(network, model, update, single, threading, method, tolerance, on_divergence,
                      branch_flows)


def _solve(
    network: Network,
    model: Any,
    update: dict[Any, Any],
    single: bool,
    threading: int,
    method: str,
    tolerance: float,
    on_divergence: str,
    branch_flows: bool = False,
) -> Any:
    from power_grid_model import ComponentType
    from power_grid_model.errors import PowerGridBatchError, PowerGridError

    methods = [method] if method == "newton_raphson" else [method, "newton_raphson"]
    for attempt, meth in enumerate(methods):
        try:
            out = model.calculate_power_flow(
                update_data=update,
                threading=threading,
                calculation_method=meth,
                error_tolerance=tolerance,
                max_iterations=100,
                output_component_types=(
                    {ComponentType.node: ["u_pu"], ComponentType.line: ["s_from", "s_to"]}
                    if branch_flows else {ComponentType.node: ["u_pu"]}),
                continue_on_batch_error=on_divergence == "nan" and attempt == len(methods) - 1,
            )
            break
        except (PowerGridBatchError, PowerGridError) as exc:
            if attempt + 1 < len(methods):
                continue
            raise WdrmpcError(
                f"AC power flow of {network.name!r} did not converge ({exc}); the injections "
                "are probably beyond the network's loadability"
            ) from exc
    v = np.array(out[ComponentType.node]["u_pu"], dtype=np.float64)
    s_mva = None
    if branch_flows:
        line = out[ComponentType.line]
        flows = np.maximum(np.asarray(line["s_from"], dtype=np.float64),
                           np.asarray(line["s_to"], dtype=np.float64)) / 1e6
        s_mva = np.zeros(v.shape)
        s_mva[..., 1:] = flows  # line k feeds node k + 1 (_build_model)
    batch_error = getattr(model, "batch_error", None)
    if on_divergence == "nan" and batch_error is not None:
        failed = np.asarray(batch_error.failed_scenarios, dtype=np.int64)
        v[failed] = np.nan
        if s_mva is not None:
            s_mva[failed] = np.nan
    if s_mva is None:
        return v[0] if single else v
    return (v[0], s_mva[0]) if single else (v, s_mva)
