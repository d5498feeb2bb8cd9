"""The voltage-unbalance family of three-phase feeders in the evaluation.

On a three-phase spec the unbalance rows are voltage rows of *unbalance nodes* that read
``mid + (V_phi - mean V) * half / u_max`` (:class:`~wdrmpc.mpc.PhaseSpec`): within the
voltage limits exactly when the phase's deviation from its bus's mean is within
``u_max``. The evaluation keeps them apart from the voltage limits, as the family
``voltage_unbalance``, with violations in p.u. of deviation beyond ``u_max``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from wdrmpc.mpc import Stage2Spec

__all__ = ["group_kinds", "unbalance_nodes", "unbalance_scale", "voltage_families"]


def unbalance_nodes(spec: Stage2Spec) -> np.ndarray:
    """The spec's unbalance nodes (none on a single-phase network)."""
    ph = getattr(spec, "phases", None)
    if ph is None:
        return np.zeros(0, dtype=np.int64)
    return np.asarray(ph.unbalance, dtype=np.int64)


def unbalance_scale(spec: Stage2Spec) -> float:
    """``half / u_max``: an unbalance node's reading per p.u. of deviation (a three-phase
    spec's)."""
    if spec.phases is None:
        raise ValueError("a single-phase spec has no unbalance nodes")
    return float(spec.phases.unbalance_scale)


def voltage_families(spec: Stage2Spec, v: np.ndarray, over: Callable[..., np.ndarray]
                     ) -> dict[str, np.ndarray]:
    """``voltage`` (and ``voltage_unbalance``) violations of realised values ``v``
    ``(n, Tl, nodes)``, by ``over(x, lo, hi)``."""
    lo, hi = spec.v_min_pu, spec.v_max_pu
    u = unbalance_nodes(spec)
    if u.size == 0:
        return {"voltage": over(v[:, :, 1:], lo, hi)}
    volt = np.setdiff1d(np.arange(1, spec.n_nodes), u)
    return {"voltage": over(v[:, :, volt], lo, hi),
            "voltage_unbalance": over(v[:, :, u], lo, hi) / unbalance_scale(spec)}


def group_kinds(unbalance: np.ndarray | None) -> list[tuple[str, Any]]:
    """The fast path's node groups per family: every group is ``voltage`` unless some are
    of unbalance nodes."""
    if unbalance is None or not np.any(unbalance):
        return [("voltage", slice(None))]
    mask = np.asarray(unbalance, dtype=bool)
    return [("voltage", ~mask), ("voltage_unbalance", mask)]
