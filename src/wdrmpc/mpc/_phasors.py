"""The linearised complex phase voltages of LinDist3Flow: magnitudes and angles.

LinDist3Flow's squared magnitudes come from the real part of the linear complex drop
across a line (FORMULATION section 10). With ``u = V / a`` each phase's voltage over its
nominal phasor (``a`` the phase's ``1, e^{-j2pi/3}, e^{j2pi/3}``), the currents taken at the
nominal phasors and ``K = Gamma o conj(Z)`` the line's block,

    u_j = t u_i - conj(K s),      s = P + jQ the line's flows,

whose real part gives ``w_j = t^2 w_i + M_P P + M_Q Q`` (``M_P = -2 Re K``, ``M_Q =
2 Im K``, the network's ``m_p``, ``m_q``) and whose imaginary part gives the angle
``theta = Im u`` (radians from the nominal angle, ``|V| ~ 1``):

    theta_j = theta_i + (M_Q P - M_P Q) / 2,

the same blocks with their roles swapped; a regulator or transformer passes its primary's
angle on (the rows of the network's ``t``, scaled to sum to one: a delta-wye secondary
takes the mean of its two primary phases', its common 30 degree shift left out, which no
unbalance measure reads). The flows are LinDist3Flow's: the subtree sums, spread over the
two primary phases behind a delta-wye transformer where the network carries that spread
(its ``up``). The source's angles are nominal. Both parts
are linear in the injections, so :func:`linear_phasors` is the affine model of the complex
phase voltages the unbalance measures of the standards (line-to-line magnitudes, symmetric
components) are read from (:mod:`wdrmpc.families`), compared with OpenDSS's complex
voltages in ``tests/test_unbalance_measures.py``.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

if TYPE_CHECKING:
    from wdrmpc.mpc._phase import PhaseSpec
    from wdrmpc.network import PhaseNetwork

__all__ = ["MAX_ANGLE_ENTRIES", "PhaseAngles", "angle_sensitivities", "linear_phasors",
           "nominal_angles"]

_CACHE: weakref.WeakKeyDictionary[PhaseNetwork, PhaseAngles] = weakref.WeakKeyDictionary()


def nominal_angles(network: PhaseNetwork) -> np.ndarray:
    """``(P,)`` each phase node's nominal angle (radians): ``0, -2pi/3, 2pi/3`` for phases
    a, b, c."""
    return -2.0 * np.pi / 3.0 * (np.asarray(network.node_phase, dtype=float) - 1.0)


class PhaseAngles:
    """The factorised angle model of one :class:`~wdrmpc.network.PhaseNetwork` (module
    docstring): :meth:`angles` of per-unit injections, two sparse triangular solves."""

    def __init__(self, network: PhaseNetwork) -> None:
        self.network = network
        n = network.n_nodes
        eye = sp.identity(n, format="csc")
        # the flows into each node: the subtree sums, spread over the primary phases behind a
        # delta-wye transformer where the network has that spread (``up``: complex), as
        # LinDist3Flow's own flows are
        up = getattr(network, "up", None)
        if up is None:
            child = np.flatnonzero(network.parent >= 0)
            up = sp.csc_matrix((np.ones(child.size), (network.parent[child], child)),
                               shape=(n, n))
        up = sp.csc_matrix(up)
        self._complex = bool(np.any(np.asarray(up.data).imag))
        spread = up if self._complex else up.real
        self._flows = splu((eye.astype(spread.dtype) - spread).tocsc(), permc_spec="NATURAL")
        t = sp.csr_matrix(network.t)
        rows = np.asarray(t.sum(axis=1)).reshape(-1)
        scale = np.divide(1.0, rows, out=np.zeros(n), where=rows != 0)
        self._angles = splu((eye - sp.diags(scale) @ t).tocsc(), permc_spec="NATURAL")
        self._m_p = sp.csr_matrix(network.m_p)
        self._m_q = sp.csr_matrix(network.m_q)

    @classmethod
    def of(cls, network: PhaseNetwork) -> PhaseAngles:
        """The model of ``network`` (cached per network)."""
        out = _CACHE.get(network)
        if out is None:
            out = _CACHE[network] = cls(network)
        return out

    def angles(self, p_inj: np.ndarray, q_inj: np.ndarray) -> np.ndarray:
        """``theta`` (radians from nominal) per phase node for per-unit injections ``(P,)``
        or ``(S, P)`` (injection positive)."""
        p = np.asarray(p_inj, dtype=float)
        q = np.asarray(q_inj, dtype=float)
        n = self.network.n_nodes
        if self._complex:
            f = self._flows.solve(np.ascontiguousarray(-(p + 1j * q).reshape(-1, n).T))
            fp, fq = np.ascontiguousarray(f.real), np.ascontiguousarray(f.imag)
        else:
            fp = self._flows.solve(np.ascontiguousarray(-p.reshape(-1, n).T))
            fq = self._flows.solve(np.ascontiguousarray(-q.reshape(-1, n).T))
        theta = self._angles.solve(0.5 * (self._m_q @ fp - self._m_p @ fq))
        out: np.ndarray = theta[:, 0] if p.ndim == 1 else theta.T
        return out


def linear_phasors(network: PhaseNetwork, p_inj: np.ndarray | None = None,
                   q_inj: np.ndarray | None = None) -> np.ndarray:
    """``(..., P)`` the linearised complex phase voltages (p.u. of each bus's
    line-to-neutral base): LinDist3Flow's magnitudes ``sqrt(w)`` at the nominal angles plus
    :meth:`PhaseAngles.angles`, for per-unit injections (default: the feeder's own)."""
    from wdrmpc.network import lindist3flow

    if p_inj is None or q_inj is None:
        p_inj = np.asarray(network.p_fixed) - np.asarray(network.p_load)
        q_inj = np.asarray(network.q_fixed) - np.asarray(network.q_load)
    mag = lindist3flow(network, p_inj, q_inj)
    theta = PhaseAngles.of(network).angles(np.asarray(p_inj), np.asarray(q_inj))
    out: np.ndarray = mag * np.exp(1j * (nominal_angles(network) + theta))
    return out


#: Above this many entries (angle nodes x grid nodes) the dense angle map of the LVUR and
#: VUF rows is refused (IEEE 123: 240 x 280; IEEE 9500 would need about 3000 x 9500).
MAX_ANGLE_ENTRIES = 4_000_000


def angle_sensitivities(phases: PhaseSpec, nodes: np.ndarray, load_scale: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                   np.ndarray]:
    """``(m0, nominal, rel0, a_p, a_q)`` of phase ``nodes`` (``families.PhasorSource``):
    the reference magnitudes ``phases.v_ref``, the nominal angles, the reference angles from
    nominal at the feeder's fixed injections and its loads x ``load_scale`` (the point the
    magnitudes are linearised at), and ``(k, n)`` the angles per MW and per MVAr injected at
    the grid's ``n`` nodes (:class:`PhaseAngles`, per unit, through ``phases.spread``)."""
    from wdrmpc.errors import ConfigError

    net = phases.network
    nodes = np.asarray(nodes, dtype=np.int64)
    n_p = net.n_nodes
    n = phases.spread.shape[1]
    if nodes.size * n > MAX_ANGLE_ENTRIES:
        raise ConfigError(
            f"grid.unbalance: the LVUR and VUF rows of feeder {net.name!r} need a dense angle "
            f"map of {nodes.size} phase nodes x {n} grid nodes ({nodes.size * n:,} entries, "
            f"more than {MAX_ANGLE_ENTRIES:,}); set grid.unbalance = 'pvur' on this feeder")
    model = PhaseAngles.of(net)
    eye = np.eye(n_p)
    zero = np.zeros((n_p, n_p))
    th_p = model.angles(eye, zero)[:, nodes].T  # (k, P): per p.u. injected at each node
    th_q = model.angles(zero, eye)[:, nodes].T
    spread = sp.csr_matrix(phases.spread)
    a_p = np.asarray(spread.T @ th_p.T).T / phases.mw_per_pu
    a_q = np.asarray(spread.T @ th_q.T).T / phases.mw_per_pu
    p_ref = np.asarray(net.p_fixed) - load_scale * np.asarray(net.p_load)
    q_ref = np.asarray(net.q_fixed) - load_scale * np.asarray(net.q_load)
    rel0 = model.angles(p_ref, q_ref)[nodes]
    return (np.asarray(phases.v_ref)[nodes], nominal_angles(net)[nodes], rel0, a_p, a_q)
