"""AC power flows of a three-phase feeder by OpenDSS, one compiled circuit re-solved.

:class:`DssFlow` compiles the feeder's own file once in an OpenDSS context of its own
(the circuit :func:`~wdrmpc.network.load_feeder` reads is left alone), solves it at its own
loads with its regulator and capacitor controls acting, exactly as the reader does, and
then turns the controls off (``Set ControlMode=OFF``): the regulators stay at the taps of
that solve and the capacitors in its states, which are the taps and states the
LinDist3Flow model is built with. Each later :meth:`DssFlow.solve` sets the feeder's loads
to their nominal power times a scale and the powers of added constant-power elements, one
single-phase ``Load`` per model node that carries extra injections, and re-solves in
snapshot mode from the previous solution.

The added elements are ``Load`` elements with ``model=1`` (constant P and Q), ``status=
fixed`` (no load multiplier) and ``vminpu=0.5, vmaxpu=1.5`` (constant power over every
voltage a feeder runs at; OpenDSS's default 0.95-1.05 would turn them into impedances
outside that band), their power the negative of the injection: a generator is a negative
load. A balanced injection on a bus's three phases is three such loads with a third each,
which is what a wye three-phase constant-power element is.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from wdrmpc.errors import NetworkError
from wdrmpc.network._dss_elements import _terminals
from wdrmpc.network._lindist3flow import OperatingPoint
from wdrmpc.network._opendss import FEEDER_COMMANDS, _compile, _dss, feeder_path
from wdrmpc.network._threephase import DSS_PREFIX, PhaseNetwork

__all__ = ["DssFlow", "daily_load_shape"]

_PREFIX = "wdrmpc_inj"
_MAX_ITERATIONS = 200


def _context() -> Any:
    dss = _dss()
    engine = getattr(dss, "dss", dss)
    new = getattr(engine, "NewContext", None)
    return new() if new is not None else engine


def _freeze_generators(dss: Any) -> tuple[str, ...]:
    """Every ``Generator`` whose model is not constant P and Q (``model=1``) set to
    ``model=1`` at the kW and kvar it produced in the base solve, as the LinDist3Flow model
    holds it; the names changed. The caller re-solves.

    ``Set ControlMode=OFF`` freezes the regulators and capacitors but not a voltage-
    regulating generator (``model=3``), which re-balances its kvar inside each solve: IEEE
    9500's ``steamgen1`` does so at its reactive limit and the solve then cycles between two
    voltages 0.0046 p.u. apart at its bus, never converging (every flow of a scenario's
    period at 94 % load diverged before)."""
    gen, ce = dss.Generators, dss.CktElement
    solved = []
    ok = gen.First()
    while ok:
        if int(gen.Model()) != 1:
            p, q = ce.TotalPowers()[:2]  # the active generator's, consumption positive
            solved.append((gen.Name(), -float(p), -float(q)))
        ok = gen.Next()
    for name, kw, kvar in solved:
        dss.Text.Command(f"generator.{name}.model=1 kw={kw:.12g} kvar={kvar:.12g}")
    return tuple(name for name, _, _ in solved)


class DssFlow:
    """The feeder's OpenDSS circuit, compiled once, for repeated AC power flows.

    Parameters
    ----------
    network : PhaseNetwork
        The feeder (its ``source`` file and ``commands`` are compiled again).
    nodes : sequence of int, optional
        Model phase nodes that get an added constant-power element (the devices of a
        scenario); :meth:`solve` takes their powers in this order.
    tolerance : float, optional
        OpenDSS's convergence tolerance on the voltages (p.u.; OpenDSS's own default is
        1e-4). Where the feeder's base solve does not converge at it (IEEE 9500's stalls
        above 1e-6), the tightest of 10x, 100x, ... up to 1e-4 that does is used:
        :attr:`tolerance` says which.

    Raises
    ------
    NetworkError
        The file no longer compiles or converges, a node is not a phase node of the
        feeder, or OpenDSS's nodes are not those of the network (the file changed).

    Examples
    --------
    >>> from wdrmpc.network import DssFlow, load_feeder  # doctest: +SKIP
    >>> net = load_feeder("ieee13")  # doctest: +SKIP
    >>> flow = DssFlow(net, nodes=[10])  # doctest: +SKIP
    >>> v = flow.solve(p_kw=[50.0], q_kvar=[0.0], load_scale=0.8)  # doctest: +SKIP
    """

    def __init__(self, network: PhaseNetwork, nodes: Any = (), *, tolerance: float = 1e-6
                 ) -> None:
        self.network = network
        self.nodes = np.asarray(nodes, dtype=np.int64).reshape(-1)
        bad = self.nodes[(self.nodes < 0) | (self.nodes >= network.n_nodes)]
        if bad.size:
            raise NetworkError(f"DssFlow of {network.name!r}: nodes {bad.tolist()} are not "
                               f"phase nodes (0 .. {network.n_nodes - 1})")
        if np.unique(self.nodes).size != self.nodes.size:
            raise NetworkError(f"DssFlow of {network.name!r}: nodes repeat; give each once")
        self._dss = dss = _context()
        _compile(dss, Path(network.source), tuple(network.commands))
        dss.Text.Command("set controlmode=off")
        dss.Text.Command(f"set tolerance={float(tolerance):.6g}")
        # OpenDSS's default of 15 iterations is too few for IEEE 9500 at 1e-5 from the
        # previous realisation's solution: it converged in 5-70 at every load scale tried
        # (0.58-1.0) but in 15 only at some, the rest counted as diverged flows
        dss.Text.Command(f"set maxiterations={_MAX_ITERATIONS}")
        self.frozen_generators = _freeze_generators(dss)
        names = [n.lower() for n in dss.Circuit.AllNodeNames()]
        pos = {n: i for i, n in enumerate(names)}
        missing = [n for n in network.dss_nodes if n not in pos]
        if missing:
            raise NetworkError(f"OpenDSS's solve of {network.source} has no nodes {missing[:5]}"
                               "; the file changed since the network was read: read it again")
        self._read = np.array([pos[n] for n in network.dss_nodes], dtype=np.int64)
        self._loads = self._file_loads()
        self._scale: float | None = 1.0
        self._names = [f"{_PREFIX}{k}" for k in range(self.nodes.size)]
        for name, k in zip(self._names, self.nodes, strict=True):
            self._add(name, int(k))
        self.tolerance = self._converging_tolerance(float(tolerance))
        self._converged = bool(dss.Solution.Converged())
        self._current_at: np.ndarray | None = None

    def _converging_tolerance(self, tolerance: float) -> float:
        """The tolerance asked for, or the tightest looser one (x10 steps, at most 1e-4,
        OpenDSS's default) at which the base solve, no device power, converges."""
        dss = self._dss
        tol = tolerance
        while True:
            dss.Text.Command(f"set tolerance={tol:.6g}")
            dss.Solution.Solve()
            if dss.Solution.Converged() or tol >= 1e-4:
                return tol
            tol = min(float(f"{tol * 10.0:.6g}"), 1e-4)

    def _file_loads(self) -> list[tuple[str, float, float]]:
        """Name, kW and kvar of every load of the file (its nominal powers)."""
        ld = self._dss.Loads
        out = []
        ok = ld.First()
        while ok:
            out.append((ld.Name(), float(ld.kW()), float(ld.kvar())))
            ok = ld.Next()
        return out

    def _add(self, name: str, k: int) -> None:
        net = self.network
        if net.node_half[k]:
            raise NetworkError(f"DssFlow of {net.name!r}: node {k} is on a split-phase "
                               "secondary; added injections go on primary phase nodes")
        b = int(net.node_bus[k])
        kv = float(net.kv_base_ln[b])
        self._dss.Text.Command(
            f"new load.{name} bus1={net.buses[b]}.{int(net.node_phase[k])} phases=1 "
            f"kv={kv:.12g} kw=0 kvar=0 model=1 status=fixed vminpu=0.5 vmaxpu=1.5")

    def set_load_scale(self, scale: float) -> None:
        """Every load of the file at ``scale`` times its nominal kW and kvar."""
        scale = float(scale)
        if scale == self._scale:
            return
        ld = self._dss.Loads
        for name, kw, kvar in self._loads:
            ld.Name(name)
            ld.kW(kw * scale)
            ld.kvar(kvar * scale)
        self._scale = scale

    def solve(self, p_kw: Any = None, q_kvar: Any = None, load_scale: float | None = None
              ) -> np.ndarray:
        """``|V|`` (p.u. of each bus's line-to-neutral base) of every model node, NaN
        everywhere when OpenDSS does not converge.

        ``p_kw``, ``q_kvar`` are the injections (generation positive) at :attr:`nodes`;
        ``load_scale`` (kept from the last call when None) scales the file's loads.
        """
        dss = self._dss
        if load_scale is not None:
            self.set_load_scale(load_scale)
        k = self.nodes.size
        p = np.zeros(k) if p_kw is None else np.asarray(p_kw, dtype=float).reshape(-1)
        q = np.zeros(k) if q_kvar is None else np.asarray(q_kvar, dtype=float).reshape(-1)
        if p.size != k or q.size != k:
            raise ValueError(f"p_kw and q_kvar need {k} entries (one per added node), got "
                             f"{p.size} and {q.size}")
        ld = dss.Loads
        for name, pk, qk in zip(self._names, p, q, strict=True):
            ld.Name(name)
            ld.kW(-float(pk))
            ld.kvar(-float(qk))
        dss.Solution.Solve()
        v = np.full(self.network.n_nodes, np.nan)
        self._converged = bool(dss.Solution.Converged())
        if self._converged:
            vm = np.asarray(dss.Circuit.AllBusMagPu(), dtype=float)
            v[self.network.dss_node_index] = vm[self._read]
        return v

    def phasors(self) -> np.ndarray:
        """``(n,)`` complex voltages of the last solve at every model node (p.u. of each
        bus's line-to-neutral base, OpenDSS's angle reference); NaN where it did not
        converge or OpenDSS has no such node."""
        net = self.network
        out = np.full(net.n_nodes, np.nan + 0j)
        if not self._converged:
            return out
        raw = np.asarray(self._dss.Circuit.AllBusVolts(), dtype=float)
        volts = raw[0::2] + 1j * raw[1::2]
        base = 1e3 * net.kv_base_ln[net.node_bus[net.dss_node_index]]
        out[net.dss_node_index] = volts[self._read] / base
        return out

    def injections(self, p_kw: Any = None, q_kvar: Any = None,
                   load_scale: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The model's per-unit injections ``(n,)`` of :meth:`solve`'s arguments: the
        network's fixed injections less ``load_scale`` (the current one when None) times
        its loads, plus ``p_kw``, ``q_kvar`` at :attr:`nodes`."""
        net = self.network
        scale = self._scale if load_scale is None else float(load_scale)
        p = net.p_fixed - float(1.0 if scale is None else scale) * net.p_load
        q = net.q_fixed - float(1.0 if scale is None else scale) * net.q_load
        k = self.nodes.size
        if p_kw is not None:
            p = p.copy()
            np.add.at(p, self.nodes, np.asarray(p_kw, dtype=float).reshape(k)
                      / net.base_kva_phase)
        if q_kvar is not None:
            q = q.copy()
            np.add.at(q, self.nodes, np.asarray(q_kvar, dtype=float).reshape(k)
                      / net.base_kva_phase)
        return p, q

    def operating_point(self, p_kw: Any = None, q_kvar: Any = None,
                        load_scale: float | None = None) -> OperatingPoint:
        """:meth:`solve` these injections and loads (the taps and capacitor states as the
        circuit holds them: frozen at the base solve's unless :meth:`solve_with_controls`
        moved them) and return the solve as an
        :class:`~wdrmpc.network.OperatingPoint` of :attr:`network`, to build
        ``LinDist3Flow(network, operating_point)`` at.

        Raises
        ------
        NetworkError
            OpenDSS did not converge.
        """
        self.solve(p_kw, q_kvar, load_scale)
        if not self._converged:
            raise NetworkError(f"{self.network.name}: OpenDSS did not converge at load scale "
                               f"{self._scale}; no operating point to linearise at")
        p, q = self.injections(p_kw, q_kvar)
        return OperatingPoint(self.phasors(), p, q,
                              label=f"{self.network.name} at load scale {self._scale:g}")

    def solve_with_controls(self, p_kw: Any = None, q_kvar: Any = None,
                            load_scale: float | None = None) -> np.ndarray:
        """:meth:`solve` with the feeder's RegControls and CapControls acting (OpenDSS's
        static control loop: control iterations within the snapshot until the taps and
        states settle, from the ones the circuit holds), which then stay in their new
        taps and states for the later solves; ``|V|`` per model node, NaN where it did
        not converge. :func:`~wdrmpc.network.operate` reads the taps and states it ends
        at; NaN too where the controls have not settled within OpenDSS's
        ``MaxControlIter``."""
        sol = self._dss.Solution
        self._dss.Text.Command("set controlmode=static")
        try:
            v = self.solve(p_kw, q_kvar, load_scale)
        except Exception as exc:  # DSSException: "Max Control Iterations Exceeded"
            if "control" not in str(exc).lower():
                raise NetworkError(f"{self.network.name}: OpenDSS failed in a solve with its "
                                   f"controls: {exc}") from exc
            v = np.full(self.network.n_nodes, np.nan)
        finally:
            self._dss.Text.Command("set controlmode=off")
        if int(sol.ControlIterations()) >= int(sol.MaxControlIterations()):
            v[:] = np.nan
        if not np.all(np.isfinite(v)):
            self._converged = False  # the controls did not settle: no state to read
            v[:] = np.nan
        return v

    def branch_currents(self) -> np.ndarray:
        """``(n,)`` the AC current magnitude (A) of the last solve in the branch phase that
        feeds each model node: on a line or series reactor the larger of its two ends'
        (their difference is the line charging), on a transformer at the node's winding;
        NaN at the source nodes and everywhere when the last solve did not converge. The
        AC check judges them against :attr:`PhaseNetwork.rating_amps` (and, times the
        node's voltage, against :attr:`PhaseNetwork.rating_kva`)."""
        n = self.network.n_nodes
        if not self._converged:
            return np.full(n, np.nan)
        if self._current_at is None:
            self._current_at = self._current_positions()
        mag = np.asarray(self._dss.PDElements.AllCurrentsMagAng(), dtype=float)[0::2]
        mag = np.r_[mag, np.nan]  # position -1: no second end
        pos = self._current_at
        out: np.ndarray = np.fmax(mag[pos[:, 0]], mag[pos[:, 1]])
        return out

    def _current_positions(self) -> np.ndarray:
        """``(n, 2)`` where each node's branch conductor sits in OpenDSS's
        ``PDElements.AllCurrentsMagAng`` (its two ends on a line; -1 for none)."""
        dss, net = self._dss, self.network
        names = [e.lower() for e in dss.PDElements.AllNames()]
        size = (np.asarray(dss.PDElements.AllNumConductors(), dtype=np.int64)
                * np.asarray(dss.PDElements.AllNumTerminals(), dtype=np.int64))
        start = dict(zip(names, np.r_[0, np.cumsum(size)[:-1]].tolist(), strict=True))
        pos = np.full((net.n_nodes, 2), -1, dtype=np.int64)
        node_names = net.node_names()
        layout: dict[str, list[tuple[str, list[int]]]] = {}
        for k, edge in enumerate(net.edge):
            if not edge or edge not in start:
                continue
            if edge not in layout:
                dss.Circuit.SetActiveElement(edge)
                layout[edge] = _terminals(dss)
            bus, _, node = node_names[k].rpartition(".")
            terms = layout[edge]
            n_cond = len(terms[0][1])
            at = [t * n_cond + terms[t][1].index(int(node)) for t, (b, nodes) in enumerate(terms)
                  if b == bus and int(node) in nodes]
            if at and edge.split(".", 1)[0] in ("line", "reactor"):
                c = at[0] % n_cond
                at = [c, n_cond + c]  # the conductor at both ends
            pos[k, : len(at[:2])] = [start[edge] + a for a in at[:2]]
        return pos

    def batch(self, p_kw: Any, q_kvar: Any, load_scale: Any = None) -> np.ndarray:
        """:meth:`solve` of each row of ``p_kw``, ``q_kvar`` ``(S, k)`` (``load_scale``
        ``(S,)`` or one value): ``(S, nodes)``."""
        p = np.asarray(p_kw, dtype=float)
        q = np.broadcast_to(np.asarray(q_kvar, dtype=float), p.shape)
        s = np.broadcast_to(np.asarray(1.0 if load_scale is None else load_scale,
                                       dtype=float), p.shape[:1])
        return np.stack([self.solve(p[i], q[i], s[i]) for i in range(p.shape[0])]) \
            if p.shape[0] else np.zeros((0, self.network.n_nodes))


def daily_load_shape(network: PhaseNetwork | str) -> np.ndarray:
    """The feeder's own daily load shape: ``(24,)`` hourly multipliers, hour 0..23.

    The OpenDSS ``LoadShape`` the loads' ``daily`` property names when they share one;
    loads that name none follow OpenDSS's built-in 24-hour shape ``default`` (which the
    IEEE 123 feeder's own ``SetDailyLoadShape.DSS`` assigns to every load). ``network`` is
    a :class:`PhaseNetwork` or a name :func:`~wdrmpc.network.load_feeder` takes.

    Raises
    ------
    NetworkError
        The loads follow different shapes, or the shape is not 24 hourly points.
    """
    if isinstance(network, PhaseNetwork):
        path, commands = Path(network.source), tuple(network.commands)
    elif network.startswith(DSS_PREFIX):
        path, commands = Path(network[len(DSS_PREFIX):]).expanduser().resolve(), ()
    else:
        path, commands = feeder_path(network), FEEDER_COMMANDS.get(network, ())
    dss = _context()
    _compile(dss, path, commands)
    ld = dss.Loads
    names = set()
    ok = ld.First()
    while ok:
        names.add((ld.Daily() or "default").lower())
        ok = ld.Next()
    if len(names) != 1:
        raise NetworkError(f"the loads of {path} follow {len(names)} daily shapes "
                           f"{sorted(names)[:5]}; one feeder-wide shape is needed")
    (name,) = names
    shape = dss.LoadShape
    shape.Name(name)
    mult = np.asarray(shape.PMult(), dtype=float)
    if mult.size != 24 or float(shape.HrInterval()) != 1.0:
        raise NetworkError(f"load shape {name!r} of {path} has {mult.size} points at "
                           f"{shape.HrInterval()} h; a daily shape of 24 hourly points is needed")
    return mult
