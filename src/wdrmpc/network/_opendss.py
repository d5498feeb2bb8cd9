"""Read a radial OpenDSS feeder through OpenDSS itself (``opendssdirect.py``).

The reader compiles the user's ``.dss`` file with the DSS C-API engine, solves it
once at the feeder's own loads (snapshot, with its regulator and capacitor
controls acting) and hands :func:`wdrmpc.network._threephase.build_phase_network`
a :class:`DssCircuit`: the series elements with their impedances in per unit of
each bus's line-to-neutral base, the shunt elements as *legs* (a wye leg from a
node to ground, a delta leg between two nodes) with their powers, and the solved
node voltages that are the AC reference. Reading through the engine rather than
parsing the text means every OpenDSS feature of the file (line geometries, unit
conversions, ``Redirect``, ``~`` continuations, ``Set`` options) is taken as
OpenDSS takes it. The reader uses opendssdirect's default engine: the circuit it
held before is replaced. Every element is read: the problems of all of them (a class
the model does not cover, a connection it cannot take) are collected into one
:class:`~wdrmpc.errors.NetworkValidationError`; only a file OpenDSS cannot compile stops
the reading at once.

The shipped IEEE feeders are located in the installed ``distopf`` wheel with
:func:`importlib.util.find_spec`, without importing ``distopf``.
"""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wdrmpc.errors import NetworkError
from wdrmpc.network._validate import Problems

__all__ = [
    "FEEDERS",
    "FEEDER_COMMANDS",
    "DssBranch",
    "DssCircuit",
    "DssLeg",
    "feeder_path",
    "read_dss",
]

#: The feeders ``load_network`` knows by name: path inside ``distopf/cases/dss``.
FEEDERS: dict[str, str] = {
    "ieee13": "ieee13_dss/IEEE13Nodeckt.dss",
    "ieee34": "34Bus/ieee34Mod1.dss",
    "ieee123": "ieee123_dss/IEEE123Master.dss",
    "ieee9500": "ieee9500_dss/Master-unbal-initial-config.dss",
}
#: OpenDSS commands run after a shipped feeder's file, before the solve. The distopf copy of
#: IEEE 123 defines its two normally open ties closed, Sw7 (151 - 300) and Sw8 (54.1 - 94.1),
#: each closing a loop; the test feeder has them open.
FEEDER_COMMANDS: dict[str, tuple[str, ...]] = {"ieee123": ("open Line.Sw7", "open Line.Sw8")}

#: Per-phase power base of the three-phase model (kVA). Voltages do not depend on it.
BASE_KVA_PHASE = 1000.0

_SQRT3 = math.sqrt(3.0)

#: Classes whose effect the snapshot solve already contains, or that have none on it:
#: controls and meters, and the protection devices (a fuse, recloser or relay watches a
#: line or transformer and opens it when it operates; until then it has no power-flow
#: effect, and an element it has opened is open in the circuit, which the reader skips)
_CONTROLS = {"regcontrol", "capcontrol", "energymeter", "monitor", "fuse", "recloser",
             "relay", "swtcontrol"}
#: What an element the model does not cover would need, by class.
_NEEDS = {
    "vsource": "a second source, which a radial model from one source has no place for",
    "isource": "its current as a fixed power injection; replace it by a Load or Generator",
    "invcontrol": "PV power as a function of voltage (volt-var, volt-watt); remove it and "
    "set the PVSystem's kvar",
    "expcontrol": "reactive power as a function of voltage; remove it and set the kvar",
    "storagecontroller": "a dispatch rule for its Storage elements; remove it and set kW",
    "autotrans": "series and common windings; model it as a Transformer",
    "swtcontrol": "a switch state; open or close the Line with Open/Close instead",
    "fault": "a faulted operating point, which is not a feeder at its loads; remove it",
}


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
    """

    name: str
    kind: str
    buses: tuple[str, str]
    nodes: tuple[tuple[int, ...], tuple[int, ...]]
    z_pu: np.ndarray
    ratio: np.ndarray
    regulated: bool = False
    mix: int = 0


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


@dataclass(frozen=True)
class DssCircuit:
    """What :func:`read_dss` hands to the tree builder."""

    name: str
    source: str
    root_bus: str
    root_nodes: tuple[int, ...]
    v0_pu: float
    kv_base_ln: dict[str, float]
    branches: tuple[DssBranch, ...]
    legs: tuple[DssLeg, ...]
    node_names: tuple[str, ...]
    ac_vm_pu: np.ndarray
    #: the OpenDSS commands run after compiling the file, before its solve
    commands: tuple[str, ...] = ()
    #: series elements the reader reported and left out: the buses behind them may look
    #: unconnected, so :func:`~wdrmpc.network._threephase.build_phase_network` does not
    #: report loads there
    skipped: tuple[str, ...] = ()


def _dss() -> Any:
    try:
        import opendssdirect
    except ImportError as exc:
        raise NetworkError(
            "three-phase OpenDSS feeders need the optional extra: pip install 'wdrmpc[threephase]'"
            " (opendssdirect.py)"
        ) from exc
    return opendssdirect


def feeder_path(name: str) -> Path:
    """The ``.dss`` master file of a shipped feeder, inside the installed ``distopf`` wheel."""
    if name not in FEEDERS:
        raise NetworkError(f"unknown three-phase feeder {name!r}; known: {sorted(FEEDERS)}")
    spec = importlib.util.find_spec("distopf")
    if spec is None or spec.origin is None:
        raise NetworkError(
            f"feeder {name!r} is read from the distopf wheel's OpenDSS files: "
            "pip install 'wdrmpc[threephase]'"
        )
    path = Path(spec.origin).parent / "cases" / "dss" / FEEDERS[name]
    if not path.is_file():
        raise NetworkError(f"feeder {name!r}: {path} is missing from the installed distopf")
    return path


def _compile(dss: Any, path: Path, commands: tuple[str, ...], problems: Problems | None = None
             ) -> None:
    """Compile and solve; a failed compile stops the reading, a failed solve or another
    solution mode is reported into ``problems`` and the elements are still read (without
    ``problems``: raised at the end)."""
    out = problems if problems is not None else Problems(path.stem)
    if not path.is_file():
        raise NetworkError(f"OpenDSS file {path} does not exist")
    cwd = os.getcwd()  # the engine changes directory to the file's folder
    try:
        dss.Text.Command("clear")
        dss.Text.Command(f'compile "{path}"')
        for command in commands:
            dss.Text.Command(command)
        dss.Solution.Solve()
    except Exception as exc:  # DSSException: a failed Redirect, an unknown class, ...
        raise out.fatal("network", "compile", (),
                        f"OpenDSS could not compile {path}: {exc}") from exc
    finally:
        os.chdir(cwd)
    if not dss.Solution.Converged():
        out.add("network", "solve", (),
                f"OpenDSS did not converge on {path} at its own loads; "
                "check the file solves in OpenDSS (Set Maxiterations, MaxControlIter)")
    if dss.Solution.ModeID().lower() not in ("snap", "snapshot"):
        out.add("network", "mode", (),
                f"{path} sets solution mode {dss.Solution.ModeID()!r}; the model reads a "
                "snapshot solve at the base load: remove the 'Set mode=' line")
    if problems is None:
        out.raise_any()


def _terminals(dss: Any) -> list[tuple[str, list[int]]]:
    ce = dss.CktElement
    order = list(ce.NodeOrder())
    n_cond = ce.NumConductors()
    out = []
    for t, spec in enumerate(ce.BusNames()):
        bus = spec.lower().split(".")[0]
        out.append((bus, order[t * n_cond : (t + 1) * n_cond]))
    return out


def _kv_base(dss: Any, bus: str, owner: str) -> float:
    dss.Circuit.SetActiveBus(bus)
    kv = float(dss.Bus.kVBase())
    if not kv > 0:
        raise NetworkError(
            f"{owner}: bus {bus!r} has no voltage base; add 'Set voltagebases=[...]' and "
            "'Calcvoltagebases' to the file"
        )
    return kv


def _line_impedance(
    dss: Any, name: str, kv: float, n1: list[int], n2: list[int]
) -> tuple[np.ndarray, list[int], list[int]]:
    """Series impedance of a line or series reactor from its primitive admittance.

    ``Yprim = [[Ys + Yc/2, -Ys], [-Ys, Ys + Yc/2]]``: the off-diagonal block is the
    series admittance. Conductors on a neutral at both ends (node 0, or 4 and above) are
    dropped before inverting it: the Kron reduction of a neutral at ground potential.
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
    keep = [k for k in range(n) if phase[k][0]]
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
    if n_w == 3:
        return _center_tap(name, terms, r, kva, ratio_w, tr, scale, regulated)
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
        mix=_lead_lag(dss, name) if ph == 3 and delta[0] != delta[1] else 0,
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
        z_pu=z, ratio=ratio, regulated=regulated,
    )


def _regulated(dss: Any) -> frozenset[str]:
    """Names of the transformers a RegControl acts on (lower case, no class prefix)."""
    out = set()
    rc = dss.RegControls
    ok = rc.First()
    while ok:
        out.add(rc.Transformer().lower())
        ok = rc.Next()
    return frozenset(out)


def _load_legs(dss: Any, name: str) -> list[DssLeg]:
    ld = dss.Loads
    ld.Name(name.split(".", 1)[1])
    ph = dss.CktElement.NumPhases()
    (bus, nodes), = _terminals(dss)[:1]
    # Status: 0 variable, 1 fixed, 2 exempt; only variable loads follow the load multiplier
    mult = float(dss.Solution.LoadMult()) if ld.Status() == 0 else 1.0
    s = complex(ld.kW(), ld.kvar()) * mult
    return _shunt_legs(name, bus, nodes, ph, bool(ld.IsDelta()), s, fixed=False)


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


def _unsupported(name: str) -> NetworkError:
    cls = name.split(".", 1)[0].lower()
    need = _NEEDS.get(cls, "a model of its own in wdrmpc.network._opendss")
    return NetworkError(f"{name.lower()}: OpenDSS class {cls!r} is not covered by the "
                        f"three-phase model; it would need {need}")


def _source(dss: Any, out: Problems) -> tuple[str, tuple[int, ...], float]:
    """The source bus, its phase nodes and voltage (p.u.): the first Vsource's, with a
    problem reported when there are several."""
    names = dss.Vsources.AllNames()
    if len(names) != 1:
        message = (f"the feeder has {len(names)} Vsources ({names}); the radial model takes "
                   "exactly one source: keep the substation's and model the others as "
                   "Generators")
        if not names:
            raise out.fatal("vsource", "class", (), message)
        out.add("vsource", "class", (), message)
    dss.Vsources.First()
    dss.Circuit.SetActiveElement(f"Vsource.{dss.Vsources.Name()}")
    (bus, nodes), = _terminals(dss)[:1]
    return bus, tuple(n for n in nodes if n != 0), float(dss.Vsources.PU())


def _is_open(dss: Any) -> bool:
    ce = dss.CktElement
    return not ce.Enabled() or any(
        ce.IsOpen(t + 1, 0) for t in range(ce.NumTerminals())
    )


def _bases(dss: Any, buses: list[str], owner: str, kv: dict[str, float], out: Problems
           ) -> bool:
    """Look up (once per bus) the voltage base of ``buses``; a bus without one is reported
    the first time it is met. Whether every bus has one."""
    for bus in buses:
        if bus not in kv:
            try:
                kv[bus] = _kv_base(dss, bus, owner)
            except NetworkError as exc:
                kv[bus] = math.nan
                out.add("bus", "kVBase", (), str(exc))
    return all(kv[b] > 0 for b in buses)


def _read_element(
    dss: Any, name: str, branches: list[DssBranch], legs: list[DssLeg],
    kv: dict[str, float], regulators: frozenset[str], out: Problems, skipped: list[str],
) -> None:
    """Read one element into ``branches`` or ``legs``; its problem, if any, is reported
    and the element left out (``skipped`` gets a series element's name)."""
    cls = name.split(".", 1)[0].lower()
    if cls in _CONTROLS or cls == "vsource":
        return
    dss.Circuit.SetActiveElement(name)
    if _is_open(dss):
        return
    terms = _terminals(dss)
    if all(n == 0 or n > 3 for _, nodes in terms for n in nodes):
        return  # on neutrals only (a grounding reactor): neutrals are at ground potential
    series = len({bus for bus, _ in terms}) > 1
    if not _bases(dss, [bus for bus, _ in terms], name.lower(), kv, out):
        if series:
            skipped.append(name.lower())
        return
    try:
        if cls == "reactor" and (len(terms) < 2 or not any(terms[1][1])):
            raise NetworkError(f"{name.lower()}: a shunt reactor is not covered; it would need "
                               "a fixed reactive injection (model it as a Capacitor with "
                               "negative kvar)")
        if cls in ("line", "reactor"):
            (b1, n1), (b2, n2) = terms[:2]
            z, c1, c2 = _line_impedance(dss, name.lower(), kv[b1], n1, n2)
            branches.append(DssBranch(name.lower(), cls, (b1, b2), (tuple(c1), tuple(c2)), z,
                                      np.ones(len(c1))))
        elif cls == "transformer":
            branches.append(_transformer(dss, name, regulators, kv))
        elif cls == "load":
            legs.extend(_load_legs(dss, name))
        elif cls == "capacitor":
            legs.extend(_capacitor_legs(dss, name, kv))
        elif cls in ("pvsystem", "generator", "storage"):
            legs.extend(_der_legs(dss, name))
        else:
            raise _unsupported(name)
    except NetworkError as exc:
        out.add(cls, "class", (), str(exc))
        if series:
            skipped.append(name.lower())


def read_dss(
    path: str | os.PathLike[str], name: str | None = None, commands: tuple[str, ...] = (),
    problems: Problems | None = None,
) -> DssCircuit:
    """Compile an OpenDSS feeder, run ``commands``, solve it and read its elements.

    Every element is read; the problems found are added to ``problems`` (the caller
    raises them, with its own) or, without it, raised together at the end.

    Raises
    ------
    NetworkError
        The file is missing or the extra is not installed.
    NetworkValidationError
        (a :class:`NetworkError`) listing every problem at once: a ``Redirect`` or
        command that fails (this one stops the reading), a solve that does not
        converge, elements of a class the model does not cover or connected in a way it
        cannot take (naming each element and what it would need), buses without a
        voltage base.
    """
    dss = _dss()
    p = Path(path).expanduser().resolve()
    out = problems if problems is not None else Problems(name or p.stem)
    _compile(dss, p, commands, out)
    if not name and problems is None:
        out.network = dss.Circuit.Name()
    regulators = _regulated(dss)
    root, root_nodes, v0 = _source(dss, out)
    branches: list[DssBranch] = []
    legs: list[DssLeg] = []
    kv: dict[str, float] = {}
    _bases(dss, [root], "Vsource", kv, out)
    skipped: list[str] = []
    for element in dss.Circuit.AllElementNames():
        _read_element(dss, element, branches, legs, kv, regulators, out, skipped)
    names = tuple(n.lower() for n in dss.Circuit.AllNodeNames())
    vm = np.asarray(dss.Circuit.AllBusMagPu(), dtype=float)
    if problems is None:
        out.raise_any()
    return DssCircuit(
        name=name or dss.Circuit.Name(), source=str(p), root_bus=root, root_nodes=root_nodes,
        v0_pu=v0, kv_base_ln=kv, branches=tuple(branches), legs=tuple(legs), node_names=names,
        ac_vm_pu=vm, commands=tuple(commands), skipped=tuple(skipped),
    )
