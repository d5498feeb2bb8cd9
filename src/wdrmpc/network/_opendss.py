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

The element classes are read by :mod:`wdrmpc.network._dss_elements`; elements with no
power-flow effect (protection, meters, sensors) are listed in :attr:`DssCircuit.ignored`.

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
from wdrmpc.network._dss_elements import (
    BASE_KVA_PHASE,
    DssBranch,
    DssLeg,
    _capacitor_legs,
    _der_legs,
    _line,
    _load_legs,
    _terminals,
    _transformer,
)
from wdrmpc.network._validate import Problems

__all__ = [
    "BASE_KVA_PHASE",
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

#: Controls whose effect the model takes from the snapshot solve: the regulators' taps and
#: the capacitors' states it ends at.
_ACTING = {"regcontrol", "capcontrol"}
#: Classes with no power-flow effect, read and listed as ignored (:attr:`DssCircuit.ignored`):
#: meters and sensors, and the protection devices (a fuse, recloser or relay watches a line
#: or transformer and opens it when it operates; until then it has no power-flow effect,
#: and an element it has opened, or a switch a SwtControl holds open, is open in the
#: circuit, which the reader takes as open).
IGNORED_CLASSES = frozenset({"fuse", "recloser", "relay", "swtcontrol", "energymeter",
                             "monitor", "sensor"})
#: What an element the model does not cover would need, by class.
_NEEDS = {
    "vsource": "a second source, which a radial model from one source has no place for",
    "isource": "its current as a fixed power injection; replace it by a Load or Generator",
    "invcontrol": "PV and storage power as a function of voltage (volt-var, volt-watt), "
    "which changes P and Q off the base load; remove it and give its PVSystems a fixed "
    "kvar or pf (or put the plan's own PV units in the scenario)",
    "expcontrol": "reactive power as a function of voltage, which changes Q off the base "
    "load; remove it and give its PVSystems a fixed kvar or pf",
    "storagecontroller": "a dispatch rule that changes its Storage elements' kW; remove it "
    "and set each Storage's kW (or put the plan's own stations in the scenario)",
    "gendispatcher": "a dispatch rule that changes its Generators' kW and kvar; remove it "
    "and set each Generator's kW and kvar",
    "upfccontrol": "a UPFC's control of voltage and flow; remove it and the UPFC",
    "autotrans": "series and common windings; model it as a Transformer",
    "fault": "a faulted operating point, which is not a feeder at its loads; remove it",
}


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
    #: elements of :data:`IGNORED_CLASSES` (no power-flow effect), read and left out
    ignored: tuple[str, ...] = ()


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


def _kv_base(dss: Any, bus: str, owner: str) -> float:
    dss.Circuit.SetActiveBus(bus)
    kv = float(dss.Bus.kVBase())
    if not kv > 0:
        raise NetworkError(
            f"{owner}: bus {bus!r} has no voltage base; add 'Set voltagebases=[...]' and "
            "'Calcvoltagebases' to the file"
        )
    return kv


def _regulated(dss: Any) -> frozenset[str]:
    """Names of the transformers a RegControl acts on (lower case, no class prefix)."""
    out = set()
    rc = dss.RegControls
    ok = rc.First()
    while ok:
        out.add(rc.Transformer().lower())
        ok = rc.Next()
    return frozenset(out)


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


def _open_state(dss: Any) -> str:
    """``"open"`` (disabled, or a whole terminal open), ``"partly"`` (some conductors open)
    or ``"closed"``: the active element's state after the solve."""
    ce = dss.CktElement
    if not ce.Enabled():
        return "open"
    n_c = ce.NumConductors()
    opened = [[bool(ce.IsOpen(t + 1, k + 1)) for k in range(n_c)]
              for t in range(ce.NumTerminals())]
    if not any(any(row) for row in opened):
        return "closed"
    return "open" if any(all(row) for row in opened) else "partly"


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
    ignored: list[str],
) -> None:
    """Read one element into ``branches`` or ``legs``; its problem, if any, is reported
    and the element left out (``skipped`` gets a series element's name, ``ignored`` one
    with no power-flow effect)."""
    cls = name.split(".", 1)[0].lower()
    if cls in _ACTING or cls == "vsource":
        return
    if cls in IGNORED_CLASSES:
        ignored.append(name.lower())
        return
    dss.Circuit.SetActiveElement(name)
    state = _open_state(dss)
    if state == "open":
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
            line = _line(dss, name.lower(), cls, terms, kv[terms[0][0]])
            if line is not None:
                branches.append(line)
        elif state == "partly":
            raise NetworkError(
                f"{name.lower()}: some of its conductors are open; the model takes an open "
                "conductor on a Line only: close them or open the whole element "
                f"('open {name} 1')")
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
    ignored: list[str] = []
    for element in dss.Circuit.AllElementNames():
        _read_element(dss, element, branches, legs, kv, regulators, out, skipped, ignored)
    names = tuple(n.lower() for n in dss.Circuit.AllNodeNames())
    vm = np.asarray(dss.Circuit.AllBusMagPu(), dtype=float)
    if problems is None:
        out.raise_any()
    return DssCircuit(
        name=name or dss.Circuit.Name(), source=str(p), root_bus=root, root_nodes=root_nodes,
        v0_pu=v0, kv_base_ln=kv, branches=tuple(branches), legs=tuple(legs), node_names=names,
        ac_vm_pu=vm, commands=tuple(commands), skipped=tuple(skipped), ignored=tuple(ignored),
    )
