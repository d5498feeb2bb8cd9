"""The voltage-unbalance limits of three-phase buses, by the measure ``grid.unbalance``
chooses (FORMULATION section 10; docs/network.md, "Voltage unbalance"), each as rows of
the bus's linearised phase magnitudes (the grid's readings ``v``) and, for the standards'
measures, its linearised angles (affine in the injections: the source's
:meth:`PhasorSource.phase_angles`). Present on three-phase feeders.

* **PVUR** (phase magnitudes): three rows per bus, ``V_phi - (V_a + V_b + V_c) / 3``,
  judged by ``[-u, u]`` (the mean in place of the denominator: the magnitudes are within a
  few per cent of 1 p.u.). The plan keeps the grid's AC-loss margin in proportion,
  ``u (1 - margin / half)``, ``half`` the half width of ``[v_min, v_max]``.
* **LVUR** (ANSI C84.1 Annex D, NEMA MG1): three rows per bus,
  ``x_k = (L_k - mean L) / (sqrt(3) v_min)``, ``L_k`` the line-to-line magnitudes
  ``|V_a - V_b|``, ``|V_b - V_c|``, ``|V_c - V_a|`` linearised at the reference phasors
  (first order in the magnitudes and angles), within ``[-(u - m), u - m]`` (``m`` the
  model-error margin, below). The denominator
  ``sqrt(3) v_min`` is at most the bus's mean line-to-line magnitude wherever the phase
  voltages are within their limits (up to the angles' second-order term), so the rows are
  an inner approximation of ``LVUR <= u``; what they give up is at most
  ``1 - v_min / mean`` of the limit (5 % of it at 0.95 p.u. and a mean of 1).
* **VUF** (IEC 61000-4-30, EN 50160): the inscribed regular 16-gon of the circle
  ``|V_2| <= u |V_1|``, ``|V_1|`` linearised (a convex function above its tangent, so the
  linearised ``|V_1|`` is below it and the polygon stays inside): sixteen rows per bus,
  ``x_k = Re(e^{-j 2 pi k / 16} V_2) - u cos(pi / 16) |V_1|_lin + m <= 0`` (the lower side
  ``-4 u cos(pi / 16)`` is implied by the opposite row). The polygon gives up at most
  ``1 - cos(pi / 16) = 1.9 %`` of the limit.

LVUR and VUF cover the model's error against AC inside their limits: the rows' limit is
the measure's less ``grid.unbalance_row_margin_pu`` (default 0.005, above the largest
error measured against OpenDSS on the IEEE feeders), and the plan keeps the grid's
AC-loss margin in proportion inside that, as for PVUR. Every row is judged by its own
limits, so the LinDist3Flow estimate of the family judges the model at the limit less
its error margin; the AC check judges OpenDSS's voltages at the limit itself
(:mod:`wdrmpc.evaluation`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np
import scipy.sparse as sp

from wdrmpc.families._family import Family, PhaseBus, Rows, RowSource

if TYPE_CHECKING:
    from wdrmpc.config import GridConfig

__all__ = ["VOLTAGE_UNBALANCE", "VUF_SIDES", "PhasorSource"]

_NAME = "voltage_unbalance"
#: The VUF polygon's sides.
VUF_SIDES = 16
_H = np.exp(2j * np.pi / 3.0)
_SQRT3 = float(np.sqrt(3.0))


#: ``(m0, nominal, rel0, a_p, a_q)`` of phase nodes ``(k,)`` (:class:`PhasorSource`)
Angles = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class PhasorSource(Protocol):
    """What the LVUR and VUF rows read of a phase grid beyond a :class:`RowSource`."""

    def phase_angles(self, nodes: np.ndarray) -> Angles:
        """Of phase ``nodes`` ``(k,)``: ``m0`` the reference magnitudes (the grid's readings
        there at the linearisation point), ``nominal`` the nominal angles and ``rel0`` the
        reference angles from nominal (radians), and ``a_p``, ``a_q`` ``(k, n_base)`` the
        angles from nominal per MW and per MVAr injected at each grid node (they are
        linear in the injections: ``theta = nominal + a_p p + a_q q``)."""
        ...


def _declare(source: RowSource, grid: GridConfig) -> Rows | None:
    """The rows of ``grid.unbalance`` (module docstring)."""
    buses = source.phase_buses()
    if not buses:
        return None
    measure = str(grid.unbalance)
    if measure == "pvur":
        return _pvur(source, grid, buses)
    phase_angles: Callable[[np.ndarray], Angles] | None = getattr(source, "phase_angles",
                                                                    None)
    if phase_angles is None:
        raise ValueError(f"grid.unbalance = {measure!r} needs the grid's phase angles, which "
                         "this grid model does not give; set grid.unbalance = 'pvur'")
    nodes = np.concatenate([b.nodes for b in buses]).astype(np.int64)
    angles = phase_angles(nodes)
    # each bus's nodes in the order a, b, c (the sequence components read it), by their
    # nominal angles 0, -120 and +120 degrees
    phase = np.rint(-np.asarray(angles[1]) / (2.0 * np.pi / 3.0)).astype(np.int64) % 3
    order = (np.argsort(phase.reshape(-1, 3), axis=1)
             + 3 * np.arange(len(buses))[:, None]).reshape(-1)
    nodes = nodes[order]
    m0, nominal, rel0, a_p, a_q = (np.asarray(a)[order] for a in angles)
    angles = (m0, nominal, rel0, a_p, a_q)
    if measure == "lvur":
        coef, const, lo, hi = _lvur(angles, grid)
    else:
        coef, const, lo, hi = _vuf(angles, grid)
    v_sens, p_sens, q_sens, offset = _rows_of(int(source.n_base), nodes, angles, coef, const)
    n_b, n_r = coef.shape[:2]
    e = n_b * n_r
    u = float(grid.unbalance_max_pu)
    span = grid.v_max_pu - grid.v_min_pu
    tag = ("ab", "bc", "ca") if measure == "lvur" else tuple(f"v2_{k}" for k in range(n_r))
    what = ("line voltage of bus" if measure == "lvur" else "negative sequence of bus")
    return Rows(
        family=_NAME, v_sens=v_sens, p_sens=p_sens, q_sens=q_sens, offset=offset,
        lo=np.full(e, lo), hi=np.full(e, hi),
        margin=np.full(e, grid.voltage_margin_pu * (hi - lo) / span),
        element=np.arange(e), element_node=np.repeat(nodes[0::3], n_r),
        limit=np.full(e, u), words=tuple(what for _ in range(e)),
        names=tuple(f"{b.name}.{measure}_{t}" for b in buses for t in tag))


def _pvur(source: RowSource, grid: GridConfig, buses: tuple[PhaseBus, ...]) -> Rows:
    rows, cols, vals = [], [], []
    for j, bus in enumerate(buses):
        for i, k in enumerate(bus.nodes):
            for m in bus.nodes:
                rows.append(3 * j + i)
                cols.append(int(m))
                vals.append((1.0 if m == k else 0.0) - 1.0 / 3.0)
    e = 3 * len(buses)
    u = float(grid.unbalance_max_pu)
    half = 0.5 * (grid.v_max_pu - grid.v_min_pu)
    empty = sp.csr_array((e, source.n_base))
    return Rows(
        family=_NAME, v_sens=sp.csr_array((vals, (rows, cols)), shape=(e, source.n_base)),
        p_sens=empty, q_sens=empty, offset=np.zeros(e), lo=np.full(e, -u), hi=np.full(e, u),
        margin=np.full(e, u * grid.voltage_margin_pu / half),
        element=np.arange(e), element_node=np.concatenate([b.nodes for b in buses]),
        limit=np.full(e, u),
        words=tuple(f"phase {x} of bus" for _ in buses for x in "abc"),
        names=tuple(f"{b.name}.unbalance_{x}" for b in buses for x in "abc"))


def _reference(angles: Angles) -> np.ndarray:
    """``(B, 3)`` the reference phasors."""
    m0, nominal, rel0 = (np.asarray(a, dtype=float).reshape(-1, 3) for a in angles[:3])
    out: np.ndarray = m0 * np.exp(1j * (nominal + rel0))
    return out


def _lvur(angles: Angles, grid: GridConfig
          ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """``(B, 3, 3)`` each row's derivative by the bus's phasors (complex: ``dx = Re(coef
    dV)``), ``(B, 3)`` its reference value, and its limits (module docstring)."""
    v0 = _reference(angles)
    d0 = v0 - np.roll(v0, -1, axis=1)  # (B, 3): ab, bc, ca
    l0 = np.abs(d0)
    unit = np.conj(d0) / l0  # dL_k = Re(unit_k (dV_i - dV_j))
    dl = np.zeros((*d0.shape, 3), dtype=complex)  # (B, line, phase)
    for k in range(3):
        dl[:, k, k] += unit[:, k]
        dl[:, k, (k + 1) % 3] -= unit[:, k]
    centre = np.eye(3) - 1.0 / 3.0
    scale = 1.0 / (_SQRT3 * float(grid.v_min_pu))
    coef = scale * np.einsum("rk,bkp->brp", centre, dl)
    const = scale * (l0 @ centre.T)
    u = float(grid.unbalance_max_pu) - float(grid.unbalance_row_margin_pu)
    return coef, const, -u, u


def _vuf(angles: Angles, grid: GridConfig
         ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """As :func:`_lvur`, the VUF polygon's rows (module docstring)."""
    v0 = _reference(angles)
    w1 = np.array([1.0, _H, _H**2]) / 3.0
    w2 = np.array([1.0, _H**2, _H]) / 3.0
    v1 = v0 @ w1
    v2 = v0 @ w2
    u = float(grid.unbalance_max_pu) * float(np.cos(np.pi / VUF_SIDES))
    turn = np.exp(-2j * np.pi * np.arange(VUF_SIDES) / VUF_SIDES)  # (R,)
    # x_k = Re(turn_k V2) - u |V1|_lin, |V1|_lin = |V1_0| + Re(conj(V1_0) / |V1_0| dV1)
    g1 = np.conj(v1) / np.abs(v1)
    coef = turn[None, :, None] * w2[None, None, :] - u * (g1[:, None, None] * w1[None, None, :])
    const = np.real(turn[None, :] * v2[:, None]) - u * np.abs(v1)[:, None]
    m = float(grid.unbalance_row_margin_pu)
    return coef, const + m, -4.0 * u, 0.0


def _rows_of(n_base: int, nodes: np.ndarray, angles: Angles, coef: np.ndarray,
             const: np.ndarray) -> tuple[sp.csr_array, sp.csr_array, sp.csr_array,
                                         np.ndarray]:
    """The rows' maps ``x = const + Re(coef . dV)``, ``dV_phi = e^{j alpha} (dm + j m0
    dtheta)`` at the reference ``alpha = nominal + rel0``, in the grid's readings at the
    phase nodes (``m``) and the injections (``theta - nominal = a_p p + a_q q``)."""
    m0, nominal, rel0 = (np.asarray(a, dtype=float).reshape(-1, 3) for a in angles[:3])
    a_p, a_q = (np.asarray(a, dtype=float) for a in angles[3:])
    rot = np.exp(1j * (nominal + rel0))
    c_m = np.real(coef * rot[:, None, :])  # (B, R, 3) per p.u. of magnitude
    c_t = np.real(coef * (1j * m0 * rot)[:, None, :])  # per radian of angle
    n_b, n_r = coef.shape[:2]
    rows = np.repeat(np.arange(n_b * n_r), 3)
    cols = np.repeat(nodes.reshape(-1, 3), n_r, axis=0).reshape(-1)
    v_sens = sp.csr_array((c_m.reshape(-1), (rows, cols)), shape=(n_b * n_r, n_base))
    p_sens = sp.csr_array(np.einsum("brk,bkn->brn", c_t, a_p.reshape(n_b, 3, -1))
                          .reshape(n_b * n_r, n_base))
    q_sens = sp.csr_array(np.einsum("brk,bkn->brn", c_t, a_q.reshape(n_b, 3, -1))
                          .reshape(n_b * n_r, n_base))
    offset = (const - np.einsum("brk,bk->br", c_m, m0)
              - np.einsum("brk,bk->br", c_t, rel0)).reshape(-1)
    return v_sens, p_sens, q_sens, offset


VOLTAGE_UNBALANCE = Family(
    name=_NAME, label="phase-voltage unbalance limits", unit="p.u.",
    soft_name="voltage unbalance", reads_pv_days=True,
    row_labels=("phase-voltage unbalance limit, upper side (with DR-CVaR margin)",
                "phase-voltage unbalance limit, lower side (with DR-CVaR margin)"),
    element="phase of bus",
    declare=_declare,
)
