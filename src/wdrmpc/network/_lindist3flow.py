"""LinDist3Flow voltages and their sparse sensitivities (FORMULATION section 10).

With the flow spread ``U`` (``U[parent, k]`` the share of node ``k``'s complex flow its
parent node carries: 1 on a line, ``e^{-+j30} / sqrt3`` on each of the two primary phases
behind a delta-wye transformer's secondary phase), the parent matrix ``T`` (``ratio^2``
at the parent, or half of it at each of the two primary phases) and the complex
consumption ``c = -(p + jq)`` per node, the complex flows into each node are
``F = (I - U)^{-1} c`` (the subtree sums, spread over the primary phases) and the squared
magnitudes solve

    (I - T) w = M_P Re F + M_Q Im F,      w_root = v0^2.

Both matrices are triangular in the network's breadth-first node order, so a
voltage solve and a column of the sensitivities ``dw/dp``, ``dw/dq`` cost two sparse
triangular solves, ``O(nodes)``, and nothing of size ``nodes^2`` is ever formed:
this is what lets the model scale to the 9,500-node feeder.

Built at an :class:`OperatingPoint` (a solved AC state: OpenDSS's complex voltages at
some loads, :meth:`~wdrmpc.network.DssFlow.operating_point`), ``Gamma`` of each branch
block is the solve's own voltage ratios ``V_phi / V_k`` of its conductors instead of the
balanced ``alpha_phi / alpha_k`` (the exact first-order term: ``conj(V_phi) (Z I)_phi =
sum_k Z_phik conj(S_k) conj(V_phi / V_k)``), and a constant per node ``e`` enters the
right-hand side so that the model gives the solve's ``|V|^2`` exactly at its injections:

    (I - T) w = M_P' Re F + M_Q' Im F + e,      e = (I - T) w_op - M_P' Re F_op - M_Q' Im F_op

``e`` holds what the lossless first-order model leaves out at the operating point (the
losses in the flows, ``|Z I|^2``, voltage-dependent loads); the sensitivities are those of
``M_P', M_Q'``. The structure and the cost are the same: only the blocks' values change.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.linalg import splu

from wdrmpc.errors import DataError
from wdrmpc.network._threephase import PhaseNetwork

__all__ = ["LinDist3Flow", "OperatingPoint", "base_voltages", "lindist3flow"]

_ALPHA = np.exp(-2j * np.pi / 3 * np.arange(3))


@dataclass(frozen=True, eq=False)
class OperatingPoint:
    """A solved AC state of a :class:`PhaseNetwork` to linearise LinDist3Flow at.

    ``v`` is the complex voltage of every model node (p.u. of its bus's line-to-neutral
    base, any common angle reference), ``p_inj, q_inj`` the per-unit injections of the
    model at which it was solved (the loads there, the fixed injections of the network the
    operator is built on, the added devices). ``label`` says where it came from.
    """

    v: np.ndarray
    p_inj: np.ndarray
    q_inj: np.ndarray
    label: str = ""


def _nominal_angles(network: PhaseNetwork) -> NDArray[np.complex128]:
    """``alpha`` of each node (half 2 of a split-phase secondary wound in opposition)."""
    a = _ALPHA[network.node_phase - 1] * np.where(network.node_half == 2, -1.0, 1.0)
    out: NDArray[np.complex128] = a.astype(complex)
    return out


class LinDist3Flow:
    """The factorised LinDist3Flow operator of one :class:`PhaseNetwork`, at balanced
    phasors around 1 p.u. or, with ``operating_point``, at a solved AC state (see the
    module's text): exact there, with the solve's voltage ratios in ``Gamma``.

    ``loss_slope`` (with an operating point) also takes the slope of the series losses
    and of the ``|Z I|^2`` term there (:class:`_LossSlope`): the model is then the
    tangent of the lossy branch equations at the operating point, the voltages held, in
    place of the lossless slope; :meth:`squared` and :meth:`sensitivities` follow it,
    :meth:`flows` and :meth:`losses` stay the lossless model's."""

    def __init__(self, network: PhaseNetwork, operating_point: OperatingPoint | None = None,
                 *, loss_slope: bool = False) -> None:
        if loss_slope and operating_point is None:
            raise DataError("loss_slope needs an operating_point to take the losses' slope at")
        self.network = network
        self.operating_point = operating_point
        self.loss_slope = loss_slope
        n = network.n_nodes
        self._m_p, self._m_q = network.m_p, network.m_q
        if operating_point is not None:
            self._m_p, self._m_q = self._blocks_at(operating_point)
        eye = sp.identity(n, format="csc")
        up = network.up.tocsc()
        # a feeder without a delta-wye spread below its source has a real U: two real
        # solves (P, Q) are 3-4 times cheaper than one complex one
        self._real = not np.any(up.data.imag)
        spread = up.real if self._real else up
        self._flows = splu((eye.astype(spread.dtype) - spread).tocsc(), permc_spec="NATURAL")
        self._volts = splu((eye - network.t).tocsc(), permc_spec="NATURAL")
        self._root = np.zeros(n)
        self._root[network.root_nodes] = network.v0**2
        if operating_point is not None:
            self._root = self._root + self._offset(operating_point)
        self._lossy: _LossSlope | None = (_LossSlope(self, operating_point)
                                          if loss_slope and operating_point is not None
                                          else None)

    def _blocks_at(self, op: OperatingPoint) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """``M_P', M_Q'``: ``G = Gamma o conj(Z)`` of the network's blocks with each entry
        ``(k, m)`` scaled by ``(V_k / alpha_k) / (V_m / alpha_m)``, which turns the balanced
        ``alpha_k / alpha_m`` into the solve's ``V_k / V_m``."""
        net = self.network
        v = np.asarray(op.v, dtype=complex).reshape(-1)
        if v.shape != (net.n_nodes,):
            raise DataError(f"operating point {op.label!r}: v has shape {v.shape}, the network "
                            f"{net.name!r} has {net.n_nodes} phase nodes")
        if not np.all(np.isfinite(v)) or np.any(np.abs(v) < 1e-3):
            bad = np.flatnonzero(~np.isfinite(v) | (np.abs(v) < 1e-3))
            raise DataError(f"operating point {op.label!r}: no voltage at nodes "
                            f"{[net.node_names()[k] for k in bad[:5]]} (the solve did not "
                            "converge, or they are de-energised); solve it again")
        u = v / _nominal_angles(net)
        a, b = net.m_p.tocsr(), net.m_q.tocsr()
        if not (np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)):
            b = (a * 0.0 + b).tocsr()  # one pattern for both (the builder gives one)
            a = (b * 0.0 + a).tocsr()
        rows = np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))
        g = (-a.data + 1j * b.data) / 2.0 * (u[rows] / u[a.indices])
        m_p = sp.csr_matrix((-2.0 * g.real, a.indices, a.indptr), shape=a.shape)
        m_q = sp.csr_matrix((2.0 * g.imag, a.indices, a.indptr), shape=a.shape)
        return m_p, m_q

    def _offset(self, op: OperatingPoint) -> NDArray[np.float64]:
        """``e``: the solve's ``(I - T) w`` less the first-order model's right-hand side at
        the operating point's injections."""
        p = self._check("operating point p_inj", op.p_inj)
        q = self._check("operating point q_inj", op.q_inj)
        if p.ndim != 1 or q.shape != p.shape:
            raise DataError(f"operating point {op.label!r}: p_inj and q_inj need shape (n,)")
        fp, fq = self._flow_pair(p, q)
        w = np.abs(np.asarray(op.v, dtype=complex).reshape(-1)) ** 2
        lhs = w - self.network.t @ w
        out: NDArray[np.float64] = lhs - (self._m_p @ fp + self._m_q @ fq)[:, 0] - self._root
        return out

    def _check(self, name: str, values: ArrayLike) -> NDArray[np.float64]:
        x = np.asarray(values, dtype=np.float64)
        n = self.network.n_nodes
        if x.ndim not in (1, 2) or x.shape[-1] != n:
            raise DataError(f"{name} must have shape (n,) or (S, n) with n = {n} phase nodes, "
                            f"got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise DataError(f"{name} contains NaN or infinite values")
        return x

    def squared(self, p_inj: ArrayLike, q_inj: ArrayLike) -> NDArray[np.float64]:
        """``w = |V|^2`` per node for per-unit injections of shape (n,) or (S, n)."""
        p = self._check("p_inj", p_inj)
        q = self._check("q_inj", q_inj)
        if p.shape != q.shape:
            raise DataError(f"p_inj {p.shape} and q_inj {q.shape} must have the same shape")
        if self._lossy is not None:
            rhs = self._lossy.rhs(p, q)
        else:
            fp, fq = self._flow_pair(p, q)
            rhs = self._m_p @ fp + self._m_q @ fq + self._root[:, None]
        w = self._volts.solve(np.ascontiguousarray(rhs))
        return w[:, 0] if p.ndim == 1 else w.T

    def _flow_pair(self, p: NDArray[np.float64], q: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(n, S)`` flows ``P``, ``Q`` into each node of injections ``(n,)`` or ``(S, n)``."""
        n = self.network.n_nodes
        if self._real:
            fp = self._flows.solve(np.ascontiguousarray(-p.reshape(-1, n).T))
            fq = self._flows.solve(np.ascontiguousarray(-q.reshape(-1, n).T))
            return fp, fq
        c = -(p + 1j * q).reshape(-1, n).T
        f = self._flows.solve(np.ascontiguousarray(c))
        return np.ascontiguousarray(f.real), np.ascontiguousarray(f.imag)

    def _complex_flows(self, p: NDArray[np.float64], q: NDArray[np.float64]
                       ) -> NDArray[np.complex128]:
        fp, fq = self._flow_pair(p, q)
        out: NDArray[np.complex128] = fp + 1j * fq
        return out

    def flows(self, p_inj: ArrayLike, q_inj: ArrayLike
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The lossless flows ``P, Q`` (per unit of ``base_kva_phase``, sending towards the
        node positive) on the branch phase that feeds each node, for injections of shape
        (n,) or (S, n); 0 at the source nodes' entries only from what hangs below them
        (their entry is the source's import on that phase)."""
        p = self._check("p_inj", p_inj)
        q = self._check("q_inj", q_inj)
        if p.shape != q.shape:
            raise DataError(f"p_inj {p.shape} and q_inj {q.shape} must have the same shape")
        fp, fq = self._flow_pair(p, q)
        if p.ndim == 1:
            return fp[:, 0], fq[:, 0]
        return np.ascontiguousarray(fp.T), np.ascontiguousarray(fq.T)

    def sensitivities(
        self, nodes: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``dw/dp`` and ``dw/dq`` (n x len(nodes)) of per-unit injections at ``nodes``."""
        cols = np.atleast_1d(np.asarray(nodes, dtype=np.int64))
        n = self.network.n_nodes
        if cols.size and (cols.min() < 0 or cols.max() >= n):
            raise DataError(f"sensitivity nodes must lie in [0, {n}), got {cols.tolist()}")
        if self._lossy is not None:
            return self._lossy.sensitivities(cols)
        e = np.zeros((n, cols.size), dtype=float if self._real else complex)
        e[cols, np.arange(cols.size)] = -1.0  # an injection is a negative consumption
        f = self._flows.solve(e)  # of a unit p; a unit q's is j f (the flows are C-linear)
        m_p, m_q = self._m_p, self._m_q
        if self._real:
            return self._volts.solve(np.asarray(m_p @ f)), self._volts.solve(np.asarray(m_q @ f))
        fr, fi = np.ascontiguousarray(f.real), np.ascontiguousarray(f.imag)
        kp = self._volts.solve(np.asarray(m_p @ fr + m_q @ fi))
        kq = self._volts.solve(np.asarray(m_q @ fr - m_p @ fi))
        return kp, kq

    def _loss_terms(self, p: NDArray[np.float64], q: NDArray[np.float64],
                    v: ArrayLike | None) -> tuple[NDArray[np.complex128], sp.coo_matrix]:
        """The flows ``(n, S)`` and ``C = conj(G) / (v v^T)`` on the blocks' pattern,
        ``G = Gamma o conj(Z) = (-M_P + j M_Q) / 2``, at the voltages ``v`` (default: the
        model's at ``p, q``, 1-D)."""
        f = self._complex_flows(p, q)
        v = (np.sqrt(np.maximum(self.squared(p, q), 1e-6)) if v is None
             else self._check("v", v)).reshape(-1)
        g = ((-self.network.m_p + 1j * self.network.m_q) / 2.0).tocoo()
        c = sp.coo_matrix((np.conj(g.data) / (v[g.row] * v[g.col]), (g.row, g.col)),
                          shape=g.shape)
        return f, c

    def _one_point(self, what: str, p_inj: ArrayLike, q_inj: ArrayLike
                   ) -> tuple[np.ndarray, np.ndarray]:
        """``p_inj, q_inj`` checked as one operating point (``(n,)`` each) for ``what``."""
        p = self._check("p_inj", p_inj)
        q = self._check("q_inj", q_inj)
        if p.ndim != 1 or p.shape != q.shape:
            raise DataError(f"{what}() needs p_inj and q_inj of shape (n,), got {p.shape}, "
                            f"{q.shape}")
        return p, q

    def losses(self, p_inj: ArrayLike, q_inj: ArrayLike, v: ArrayLike | None = None
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Series losses (active, reactive; p.u. of ``base_kva_phase``) of the branch phase
        feeding each node, ``(n,)``, for injections ``(n,)``: ``Re``, ``Im`` of
        ``S_k sum_j conj(S_j) conj(G_kj) / (|V_k| |V_j|)`` over the conductors ``j`` of the
        same element, which is ``I^H Z I`` with the currents ``I = conj(S / V)`` of the model's
        lossless flows ``S`` and voltages at balanced angles (FORMULATION section 10:
        ``sum r |I|^2``), the magnitudes ``v`` (default: LinDist3Flow's at these
        injections). An element's loss is the sum over its nodes; no shunt losses (line
        charging, transformer no-load losses). The network's balanced blocks, also on an
        operator built at an operating point."""
        p, q = self._one_point("losses", p_inj, q_inj)
        f, c = self._loss_terms(p, q, v)
        s = f[:, 0]
        per = np.asarray((sp.diags(s) @ c @ np.conj(s)), dtype=complex).reshape(-1)
        return per.real, per.imag

    def loss_gradient(self, p_inj: ArrayLike, q_inj: ArrayLike
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``d(total active loss)/dp``, ``d/dq`` (per unit per unit, ``(n,)``) at the
        operating point ``p_inj, q_inj`` with its voltages held (the exact derivative of
        :meth:`losses` at ``v`` = those voltages): the losses linearised there,
        ``L ~ L0 + g_p (p - p0) + g_q (q - q0)``. Zero at the source nodes."""
        p, q = self._one_point("loss_gradient", p_inj, q_inj)
        f, c = self._loss_terms(p, q, None)
        s = f[:, 0]
        a = c @ np.conj(s) + np.conj(c.T @ s)  # dL = Re(ds^T a)
        if self._real:
            b = (self._flows.solve(np.ascontiguousarray(a.real), trans="T")
                 + 1j * self._flows.solve(np.ascontiguousarray(a.imag), trans="T"))
        else:
            b = self._flows.solve(np.ascontiguousarray(a, dtype=complex), trans="T")
        g_p, g_q = -b.real, b.imag  # ds = -(I - U)^{-1} e for a unit p, -j times that for q
        g_p[self.network.root_nodes] = 0.0
        g_q[self.network.root_nodes] = 0.0
        return np.asarray(g_p, dtype=float), np.asarray(g_q, dtype=float)

    @cached_property
    def base_injections(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The feeder's own per-unit injections: fixed injections less nominal loads."""
        net = self.network
        return net.p_fixed - net.p_load, net.q_fixed - net.q_load


class _LossSlope:
    """The affine model with the losses' slope at the operating point (``loss_slope``).

    With the operating point's model flows ``S`` (sending towards each node), currents
    ``I = conj(S / V)`` and drops ``Z I`` of each element (``Z`` from the blocks,
    ``conj(Z) = G_bal / Gamma_bal``), a deviation ``dc`` of the consumption moves the flows
    by ``dS`` with ``(I - U) dS = dc + dL``, ``dL = diag(Z I / V) dS + A conj(dS)``,
    ``A_km = Z_km conj(I_k) / conj(V_m)`` (the series loss ``(Z I)_k conj(I_k)`` of each
    conductor, the voltages held), and the voltages by ``(I - T) dw = (M_P' + D_P) dP +
    (M_Q' + D_Q) dQ`` with ``D`` the slope of ``|(Z I)_k|^2``, ``2 Re(conj((Z I)_k) Z_km
    conj(dS_m) / conj(V_m))``. ``dS`` is real-ified, ``(dP, dQ)`` interleaved per node so
    that the system stays block triangular in the node order (no fill beyond the blocks).
    """

    def __init__(self, op3: LinDist3Flow, op: OperatingPoint) -> None:
        net = op3.network
        n = net.n_nodes
        v = np.asarray(op.v, dtype=complex).reshape(-1)
        al = _nominal_angles(net)
        a, b = net.m_p.tocsr(), net.m_q.tocsr()
        if not (np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)):
            b = (a * 0.0 + b).tocsr()
            a = (b * 0.0 + a).tocsr()
        rows = np.repeat(np.arange(n), np.diff(a.indptr))
        cols = a.indices
        z = np.conj((-a.data + 1j * b.data) / 2.0 / (al[rows] * np.conj(al[cols])))
        p0 = np.asarray(op.p_inj, dtype=float).reshape(-1)
        q0 = np.asarray(op.q_inj, dtype=float).reshape(-1)
        fp, fq = op3._flow_pair(p0, q0)
        cur = np.conj((fp[:, 0] + 1j * fq[:, 0]) / v)
        drop = np.zeros(n, dtype=complex)
        np.add.at(drop, rows, z * cur[cols])
        slope = sp.csr_matrix((z * np.conj(cur[rows]) / np.conj(v[cols]), cols, a.indptr),
                              shape=(n, n))
        d = np.conj(drop[rows]) * z / np.conj(v[cols])
        self.m_p = op3._m_p + sp.csr_matrix((2.0 * d.real, cols, a.indptr), shape=(n, n))
        self.m_q = op3._m_q + sp.csr_matrix((2.0 * d.imag, cols, a.indptr), shape=(n, n))
        lhs = (sp.identity(n, format="csr") - net.up - sp.diags(drop / v)).tocsr()
        big = sp.bmat([[lhs.real - slope.real, -lhs.imag - slope.imag],
                       [lhs.imag - slope.imag, lhs.real + slope.real]]).tocsr()
        self.perm = np.empty(2 * n, dtype=np.int64)
        self.perm[0::2], self.perm[1::2] = np.arange(n), n + np.arange(n)
        self.lu = splu(big[self.perm][:, self.perm].tocsc(), permc_spec="NATURAL")
        w = np.abs(v) ** 2
        self.rhs0 = np.asarray(w - net.t @ w)
        self.p0, self.q0 = p0, q0
        self.n = n
        self.volts = op3._volts

    def _flows(self, dcr: NDArray[np.float64], dci: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``dP, dQ`` ``(n, S)`` of consumption deviations ``(n, S)``."""
        n = self.n
        x = np.empty((2 * n, dcr.shape[1]))
        x[self.perm] = self.lu.solve(np.ascontiguousarray(np.vstack([dcr, dci])[self.perm]))
        return x[:n], x[n:]

    def rhs(self, p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        n = self.n
        dcr = -(p.reshape(-1, n) - self.p0).T
        dci = -(q.reshape(-1, n) - self.q0).T
        dp, dq = self._flows(dcr, dci)
        out: NDArray[np.float64] = self.m_p @ dp + self.m_q @ dq + self.rhs0[:, None]
        return out

    def sensitivities(self, cols: NDArray[np.int64]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        e = np.zeros((self.n, cols.size))
        e[cols, np.arange(cols.size)] = -1.0  # an injection is a negative consumption
        zero = np.zeros_like(e)
        volts = self.volts
        dp, dq = self._flows(e, zero)
        kp = volts.solve(np.asarray(self.m_p @ dp + self.m_q @ dq))
        dp, dq = self._flows(zero, e)
        kq = volts.solve(np.asarray(self.m_p @ dp + self.m_q @ dq))
        return kp, kq


def lindist3flow(
    network: PhaseNetwork,
    p_inj: ArrayLike | None = None,
    q_inj: ArrayLike | None = None,
    *,
    squared: bool = False,
) -> NDArray[np.float64]:
    """LinDist3Flow voltage magnitudes per phase node (p.u. of each bus's line-to-neutral base).

    Parameters
    ----------
    network : PhaseNetwork
    p_inj, q_inj : array_like, shape (n,) or (S, n), optional
        Net per-phase injections in per unit of ``network.base_kva_phase`` (injection
        positive). Default: the feeder's own, ``p_fixed - p_load`` and ``q_fixed - q_load``.
    squared : bool
        Return ``w = |V|^2`` (linear in the injections) instead of ``sqrt(w)``.
    """
    op = LinDist3Flow(network)
    base_p, base_q = op.base_injections
    w = op.squared(base_p if p_inj is None else p_inj, base_q if q_inj is None else q_inj)
    return w if squared else np.sqrt(np.maximum(w, 0.0))


def base_voltages(network: PhaseNetwork) -> pd.DataFrame:
    """LinDist3Flow against OpenDSS at the feeder's own loads, per OpenDSS node.

    Returns
    -------
    pandas.DataFrame
        Indexed by OpenDSS's node names (``"bus.phase"``, lower case, in the order of
        ``Circuit.AllNodeNames()``; nodes the model does not cover, such as neutrals, are
        left out), columns ``lindistflow`` (``sqrt(w)`` of :func:`lindist3flow` at the
        feeder's own injections) and ``ac`` (OpenDSS's solve of the original file), both
        in p.u. of each bus's line-to-neutral base.
    """
    v = lindist3flow(network)
    return pd.DataFrame(
        {"lindistflow": v[network.dss_node_index], "ac": network.ac_vm_pu},
        index=pd.Index(network.dss_nodes, name="node"),
    )
