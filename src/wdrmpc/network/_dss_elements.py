"""The OpenDSS elements the three-phase reader takes, one reader per class.

:mod:`wdrmpc.network._opendss` walks the compiled circuit and hands each element to one of
these: a line or series reactor, a two-winding or center-tap transformer (a
:class:`DssBranch` each), a load, capacitor or DER (its :class:`DssLeg` legs). Each reads
the active element of the OpenDSS engine ``dss`` and raises a
:class:`~wdrmpc.errors.NetworkError` naming the element and the fix where the model cannot
take it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wdrmpc.errors import NetworkError

__all__ = ["BASE_KVA_PHASE", "DssBranch", "DssLeg"]

#: Per-phase power base of the three-phase model (kVA). Voltages do not depend on it.
BASE_KVA_PHASE = 1000.0
_SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class DssBranch:
    """A series element: ``kind`` is ``"line"``, ``"reactor"``, ``"transformer"`` or
    ``"center-tap"`` (a single-phase three-winding service transformer feeding a
    split-phase secondary).

    ``nodes`` holds the phase conductors' node numbers at each terminal (grounded
    conductors dropped). ``z_pu`` is the series impedance in per unit of the
    ``from`` bus's line-to-neutral base on :data:`BASE_KVA_PHASE` (lines: the
    Kron-reduced ``n x n`` matrix; transformers: diagonal, one winding impedance per
    phase; center-tap: ``2 x 2`` on the halves ``.1, .2``, see :func:`_center_tap`).
    ``ratio`` is the per-unit voltage ratio ``|V_to| / |V_from|`` of each phase at
    the solved taps (1 for lines). ``mix`` marks a three-phase transformer with one delta
    and one wye winding: its secondary phase ``k`` follows the two primary phases ``k`` and
    ``k + mix``; ``-1`` for OpenDSS's default ``LeadLag=Lag`` (ANSI Dy1 / Yd1, the low side
    lagging by 30 degrees), ``+1`` for ``Lead`` (Dy11 / Yd11).

    ``open_nodes`` are the phase nodes, at each terminal, of conductors that are open at
    either end (``Open Line.X 1 2``): they are left out of ``nodes`` and ``z_pu``, the
    closed conductors stay. Ratings: ``norm_amps``, ``emerg_amps`` (A per conductor; a
    line's ``normamps``, ``emergamps``, NaN where they are OpenDSS's defaults 400 and 600 A
    of a file that rates nothing, and for transformers) and ``kva`` (a transformer's rated
    kVA, all phases, of its first winding; NaN for lines).
    """

    name: str
    kind: str
    buses: tuple[str, str]
    nodes: tuple[tuple[int, ...], tuple[int, ...]]
    z_pu: np.ndarray
    ratio: np.ndarray
    regulated: bool = False
    mix: int = 0
    open_nodes: tuple[tuple[int, ...], tuple[int, ...]] = ((), ())
    norm_amps: float = math.nan
    emerg_amps: float = math.nan
    kva: float = math.nan
    #: a transformer's no-load (core) loss at rated voltage, kW (``%noloadloss`` of ``kva``)
    no_load_kw: float = 0.0


@dataclass(frozen=True)
class DssLeg:
    """One leg of a shunt element: power ``s_kva`` (consumption positive, complex)
    between ``node_a`` and ``node_b`` of ``bus`` (``node_b = 0``: to ground, a wye
    leg). ``fixed`` legs (capacitors, PV, generators, storage) keep their power;
    load legs are the feeder's nominal loads."""

    element: str
    bus: str
    node_a: int
    node_b: int
    s_kva: complex
    fixed: bool
    #: a load's OpenDSS ``model`` (1 constant P and Q, 2 constant impedance, 5 constant
    #: current, 8 ZIP, ...), 0 for the other elements
    model: int = 0

def _terminals(dss: Any) -> list[tuple[str, list[int]]]:
    ce = dss.CktElement
    order = list(ce.NodeOrder())
    n_cond = ce.NumConductors()
    out = []
    for t, spec in enumerate(ce.BusNames()):
        bus = spec.lower().split(".")[0]
        out.append((bus, order[t * n_cond : (t + 1) * n_cond]))
    return out


def _line_impedance(
    dss: Any, name: str, kv: float, n1: list[int], n2: list[int], closed: list[bool]
) -> tuple[np.ndarray, list[int], list[int]]:
    """Series impedance of a line or series reactor from its primitive admittance.

    ``Yprim = [[Ys + Yc/2, -Ys], [-Ys, Ys + Yc/2]]``: the off-diagonal block is the
    series admittance. Conductors on a neutral at both ends (node 0, or 4 and above) are
    dropped before inverting it: the Kron reduction of a neutral at ground potential.
    So are the conductors not ``closed`` at both ends: OpenDSS zeroes an open
    conductor's rows and columns of ``Yprim``, and the rest is the element it solves.
    """
    ce = dss.CktElement
    n = ce.NumConductors()
    y = np.asarray(ce.YPrim(), dtype=float)
    y = (y[0::2] + 1j * y[1::2]).reshape(2 * n, 2 * n)
    phase = [(1 <= n1[k] <= 3, 1 <= n2[k] <= 3) for k in range(n)]
    if any(a != b for a, b in phase):
        raise NetworkError(
            f"{name}: a conductor runs from a phase to a neutral; the model needs every "
            "conductor on a phase (1-3) at both ends or on a neutral (0, 4+) at both ends"
        )
    keep = [k for k in range(n) if phase[k][0] and closed[k]]
    ys = -y[np.ix_(keep, [n + k for k in keep])]
    try:
        z_ohm = np.linalg.inv(ys)
    except np.linalg.LinAlgError as exc:
        raise NetworkError(f"{name}: its series admittance is singular (a zero-length line?)") \
            from exc
    z_base = (kv * 1e3) ** 2 / (BASE_KVA_PHASE * 1e3)
    return z_ohm / z_base, [n1[k] for k in keep], [n2[k] for k in keep]


def _winding_kv_ln(kv: float, phases: int, nodes: list[int]) -> float:
    """Line-to-neutral equivalent of a winding's rated kV (OpenDSS gives line-to-line kV for
    polyphase windings and for single-phase windings between two phases)."""
    on_ground = phases == 1 and 0 in nodes[:2]
    return kv if on_ground else kv / _SQRT3


def _transformer(dss: Any, name: str, regulators: frozenset[str], kv_base: dict[str, float]
                 ) -> DssBranch:
    tr = dss.Transformers
    tr.Name(name.split(".", 1)[1])
    ph = dss.CktElement.NumPhases()
    terms = _terminals(dss)
    n_w = tr.NumWindings()
    kv, kva, r, tap, delta = [], [], [], [], []
    for w in range(1, n_w + 1):
        tr.Wdg(w)
        delta.append(bool(tr.IsDelta()))
        kv.append(float(tr.kV()))
        kva.append(float(tr.kVA()))
        r.append(float(tr.R()))
        tap.append(float(tr.Tap()))
    bases = [kv_base[b] for b, _ in terms]
    ratio_w = [
        _winding_kv_ln(kv[w], ph, terms[w][1]) * tap[w] / bases[w] for w in range(n_w)
    ]
    s_phase = kva[0] / ph
    scale = BASE_KVA_PHASE / s_phase
    regulated = name.split(".", 1)[1].lower() in regulators
    dss.Text.Command(f"? {name}.%noloadloss")
    no_load = float(dss.Text.Result()) / 100.0 * kva[0]
    if n_w == 3:
        return dataclasses.replace(_center_tap(name, terms, r, kva, ratio_w, tr, scale,
                                               regulated), no_load_kw=no_load)
    if n_w != 2:
        raise NetworkError(f"{name}: a {n_w}-winding transformer is not covered; the model "
                           "takes two-winding and single-phase center-tap transformers")
    z = ((r[0] + r[1] * kva[0] / kva[1]) + 1j * float(tr.Xhl())) / 100.0 * scale
    (b1, n1), (b2, n2) = terms
    if ph == 1 and (0 not in n1[:2] or 0 not in n2[:2]):
        raise NetworkError(f"{name.lower()}: a single-phase transformer between two phases is "
                           "not covered; the model needs each winding from a phase to ground")
    return DssBranch(
        name=name.lower(), kind="transformer", buses=(b1, b2),
        nodes=(tuple(n1[:ph]), tuple(n2[:ph])), z_pu=np.diag(np.full(ph, z)),
        ratio=np.full(ph, ratio_w[1] / ratio_w[0]), regulated=regulated,
        mix=_lead_lag(dss, name) if ph == 3 and delta[0] != delta[1] else 0, kva=kva[0],
        no_load_kw=no_load,
    )


def _lead_lag(dss: Any, name: str) -> int:
    dss.Text.Command(f"? {name}.leadlag")
    return 1 if dss.Text.Result().strip().lower() in ("lead", "euro") else -1


def _center_tap(
    name: str, terms: list[tuple[str, list[int]]], r: list[float], kva: list[float],
    ratio_w: list[float], tr: Any, scale: float, regulated: bool,
) -> DssBranch:
    """A split-phase service transformer as a two-conductor branch to the halves ``.1, .2``.

    With the star impedances ``z_H, z_X1, z_X2`` of the three windings (per unit on the
    high side's kVA, each winding on its own kV) and half 2 wound in opposition, the
    conductor impedance is ``[[z_H + z_X1, -z_H], [-z_H, z_H + z_X2]]`` against the source
    voltages ``(n V_p, -n V_p)``; with the halves' angles ``(alpha, -alpha)`` LinDist3Flow's
    ``Gamma o conj(Z)`` is then ``conj(z_H) + diag(conj(z_X1), conj(z_X2))``: both halves
    share the primary drop.
    """
    (b1, n1), (b2, n2), (b3, n3) = terms
    if not (b2 == b3 and n1[1:2] == [0] and n2[:2] == [1, 0] and n3[:2] == [0, 2]):
        raise NetworkError(
            f"{name}: a three-winding transformer is covered only as a split-phase center-tap "
            "(bus1=<primary>.<phase>.0, bus2=<secondary>.1.0, bus3=<secondary>.0.2)"
        )
    xhl, xht, xlt = float(tr.Xhl()), float(tr.Xht()), float(tr.Xlt())
    x_h, x_1, x_2 = (xhl + xht - xlt) / 2, (xhl + xlt - xht) / 2, (xht + xlt - xhl) / 2
    r_h, r_1, r_2 = r[0], r[1] * kva[0] / kva[1], r[2] * kva[0] / kva[2]
    z_h, z_1, z_2 = (complex(a, b) / 100.0 * scale
                     for a, b in ((r_h, x_h), (r_1, x_1), (r_2, x_2)))
    z = np.array([[z_h + z_1, -z_h], [-z_h, z_h + z_2]])
    ratio = np.array([ratio_w[1], ratio_w[2]]) / ratio_w[0]
    return DssBranch(
        name=name.lower(), kind="center-tap", buses=(b1, b2), nodes=((n1[0],), (1, 2)),
        z_pu=z, ratio=ratio, regulated=regulated, kva=kva[0],
    )

def _load_legs(dss: Any, name: str) -> list[DssLeg]:
    ld = dss.Loads
    ld.Name(name.split(".", 1)[1])
    ph = dss.CktElement.NumPhases()
    (bus, nodes), = _terminals(dss)[:1]
    # Status: 0 variable, 1 fixed, 2 exempt; only variable loads follow the load multiplier
    mult = float(dss.Solution.LoadMult()) if ld.Status() == 0 else 1.0
    s = complex(ld.kW(), ld.kvar()) * mult
    legs = _shunt_legs(name, bus, nodes, ph, bool(ld.IsDelta()), s, fixed=False)
    model = int(ld.Model())
    return [dataclasses.replace(leg, model=model) for leg in legs]


def _shunt_legs(
    name: str, bus: str, nodes: list[int], ph: int, delta: bool, s: complex, fixed: bool
) -> list[DssLeg]:
    """The legs of a load or capacitor of ``ph`` phases on the conductors ``nodes``."""
    if ph == 1:
        a, b = nodes[0], (nodes[1] if len(nodes) > 1 else 0)
        b = 0 if b > 3 else b  # to a neutral: taken at ground potential, a wye leg
        return [DssLeg(name.lower(), bus, a, b, s, fixed)]
    if delta:
        if ph != 3:
            raise NetworkError(f"{name}: a {ph}-phase delta connection is not covered; "
                               "split it into single-phase elements between two phases")
        pairs = [(nodes[0], nodes[1]), (nodes[1], nodes[2]), (nodes[2], nodes[0])]
        return [DssLeg(name.lower(), bus, a, b, s / 3, fixed) for a, b in pairs]
    return [DssLeg(name.lower(), bus, nodes[k], 0, s / ph, fixed) for k in range(ph)]


def _capacitor_legs(dss: Any, name: str, kv_base: dict[str, float]) -> list[DssLeg]:
    cap = dss.Capacitors
    cap.Name(name.split(".", 1)[1])
    terms = _terminals(dss)
    ph = dss.CktElement.NumPhases()
    (bus, nodes) = terms[0]
    if len(terms) > 1 and any(terms[1][1][:ph]):
        raise NetworkError(f"{name.lower()}: a series capacitor is not covered; the model needs it "
                           "as a line impedance (a Line with negative reactance)")
    states = list(cap.States())
    on = sum(states) / max(len(states), 1)
    delta = bool(cap.IsDelta())
    kv_rated = float(cap.kV())
    base = kv_base[bus]
    # rated leg voltage and the leg's voltage at 1 p.u. of the bus base
    wye_leg = not delta and not (ph == 1 and len(nodes) > 1 and nodes[1] != 0)
    leg_rated = kv_rated / _SQRT3 if (ph > 1 and wye_leg) else kv_rated
    leg_base = base if wye_leg else base * _SQRT3
    q = float(cap.kvar()) * on * (leg_base / leg_rated) ** 2
    return _shunt_legs(name, bus, nodes, ph, delta, complex(0.0, -q), fixed=True)


def _der_legs(dss: Any, name: str) -> list[DssLeg]:
    """PV, generators and storage at their solved output, per conductor (wye legs)."""
    ce = dss.CktElement
    (bus, nodes), = _terminals(dss)[:1]
    pw = np.asarray(ce.Powers(), dtype=float)
    legs = []
    for k, node in enumerate(nodes):
        if node == 0:
            continue
        legs.append(DssLeg(name.lower(), bus, node, 0, complex(pw[2 * k], pw[2 * k + 1]), True))
    return legs


#: OpenDSS's ``normamps`` and ``emergamps`` of a line whose file and line code set none
DEFAULT_AMPS = (400.0, 600.0)


def _line(dss: Any, name: str, cls: str, terms: list[tuple[str, list[int]]], kv: float
          ) -> DssBranch | None:
    """A line or series reactor, its open conductors left out; None when every phase
    conductor is open."""
    ce = dss.CktElement
    (b1, n1), (b2, n2) = terms[:2]
    closed = [not (ce.IsOpen(1, k + 1) or ce.IsOpen(2, k + 1)) for k in range(len(n1))]
    if not any(c for c, a in zip(closed, n1, strict=True) if 1 <= a <= 3):
        return None
    z, c1, c2 = _line_impedance(dss, name, kv, n1, n2, closed)
    opened = [k for k in range(len(n1)) if not closed[k] and 1 <= n1[k] <= 3]
    amps = (float(ce.NormalAmps()), float(ce.EmergAmps()))
    norm, emerg = (math.nan, math.nan) if amps == DEFAULT_AMPS else amps
    return DssBranch(name, cls, (b1, b2), (tuple(c1), tuple(c2)), z, np.ones(len(c1)),
                     open_nodes=(tuple(n1[k] for k in opened), tuple(n2[k] for k in opened)),
                     norm_amps=norm, emerg_amps=emerg)
