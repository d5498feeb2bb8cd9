"""Linearised DistFlow (LinDistFlow) voltage magnitudes, FORMULATION section 1."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wdrmpc.errors import DataError
from wdrmpc.network._model import Network, _check_v0

__all__ = ["lindistflow", "tree_voltages"]


def _as_injections(name: str, values: ArrayLike, n: int) -> NDArray[np.float64]:
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be numeric") from exc
    if a.ndim not in (1, 2) or a.shape[-1] != n:
        raise DataError(f"{name} must have shape (n,) or (S, n) with n = {n} nodes, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DataError(f"{name} contains NaN or infinite values")
    return a


def _check_pair(
    network: Network, p_inj_mw: ArrayLike, q_inj_mvar: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = network.n_nodes
    p = _as_injections("p_inj_mw", p_inj_mw, n)
    q = _as_injections("q_inj_mvar", q_inj_mvar, n)
    if p.shape != q.shape:
        raise DataError(f"p_inj_mw {p.shape} and q_inj_mvar {q.shape} must have the same shape")
    return p, q


def lindistflow(
    network: Network,
    p_inj_mw: ArrayLike,
    q_inj_mvar: ArrayLike,
    v0: float = 1.0,
) -> NDArray[np.float64]:
    """Voltage magnitudes by LinDistFlow (linearised around ``v0``).

    Implements FORMULATION section 1 exactly: with injections in per unit
    ``p = p_inj_mw / base_mva``, ``q = q_inj_mvar / base_mva``, the line flows
    are ``P_line = -B p``, ``Q_line = -B q`` and
    ``V = v0 - B^T (R P_line + X Q_line) / v0``. This is the linearised
    voltage-*magnitude* form (not the squared-voltage DistFlow); losses are
    ignored. The network's shunts (line charging and transformer magnetising of
    pandapower nets; none for MATPOWER cases) are added to the injections as
    constant powers at ``v0`` (:meth:`Network.shunt_injections`).

    Parameters
    ----------
    network : Network
        The radial network.
    p_inj_mw, q_inj_mvar : array_like, shape (n,) or (S, n)
        Net active (MW) and reactive (MVAr) injection per node, injection
        positive (a load is negative). Entry 0 (the root) is ignored: the root
        balances the rest.
    v0 : float, optional
        Root voltage in p.u. (default 1.0).

    Returns
    -------
    numpy.ndarray, shape (n,) or (S, n)
        Voltage magnitude per node in p.u.; entry 0 equals ``v0``.

    Raises
    ------
    DataError
        If the injections have the wrong shape or are not finite.

    Examples
    --------
    >>> from wdrmpc.network import Network
    >>> net = Network.from_arrays([1, 2], [-1, 0], [0, 0.01], [0, 0.02], [0, 1], [0, 0],
    ...                           base_kv=10.0, base_mva=1.0)
    >>> lindistflow(net, [0.0, -1.0], [0.0, 0.0]).round(6).tolist()
    [1.0, 0.99]
    """
    v0 = _check_v0(v0)
    p, q = _check_pair(network, p_inj_mw, q_inj_mvar)
    if np.any(network.g_shunt) or np.any(network.b_shunt):
        p_sh, q_sh = network.shunt_injections(v0)
        p, q = p + p_sh, q + q_sh
    return tree_voltages(network.path_matrix_sparse(), network.r, network.x,
                         network.base_mva, p, q, v0)


def tree_voltages(path: Any, r: np.ndarray, x: np.ndarray, base_mva: float, p: np.ndarray,
                  q: np.ndarray, v0: float) -> np.ndarray:
    """The LinDistFlow recursion of :func:`lindistflow` on a sparse path matrix ``path``
    (:func:`~wdrmpc.network.path_matrix_from_parent`), without a :class:`Network`.

    ``r, x`` (n,) p.u. per node (entry 0 unused); ``p, q`` (..., n) net injections in MW /
    MVAr (no shunts added). Returns (..., n) voltages in p.u.
    """
    inv_base = 1.0 / base_mva
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    shape = p.shape
    p2, q2 = p.reshape(-1, shape[-1]).T, q.reshape(-1, shape[-1]).T  # (n, S)
    # line flows (n-1, S) p.u. = subtree sums (B @ injections), then the drops summed
    # down each path (B^T @ ...): sparse, sum(depth) nonzeros, never n x n
    p_line = -(path @ p2) * inv_base
    q_line = -(path @ q2) * inv_base
    drop = path.T @ (np.asarray(r)[1:, None] * p_line + np.asarray(x)[1:, None] * q_line)
    return np.asarray(v0 - drop.T.reshape(shape) / v0, dtype=np.float64)
