"""Regulators and capacitors as they operate: OpenDSS's own control loop hour by hour.

:func:`operate` takes the hour-by-hour forecast (a load scale per hour, and optionally the
devices' forecast injections at some phase nodes), runs the feeder's RegControls and
CapControls on each hour in turn (OpenDSS's static control loop in a snapshot solve, from
the taps and states the previous hour ended at; the first hour from those of the base
solve the model is read at), and returns a :class:`ControlSchedule`: per hour the tap
position of each regulator, the state of each capacitor, the AC voltages with the controls
acting, and the network and LinDist3Flow model rebuilt at those taps and states
(FORMULATION section 10: the regulator ratios enter ``T``, ``w_j = ratio^2 w_i``; a
capacitor's state its fixed reactive injection).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from wdrmpc.errors import NetworkError
from wdrmpc.network._dss_elements import _capacitor_legs, _terminals
from wdrmpc.network._dssflow import DssFlow
from wdrmpc.network._lindist3flow import LinDist3Flow, OperatingPoint
from wdrmpc.network._threephase import PhaseNetwork, _leg_powers

__all__ = ["ControlSchedule", "network_at", "operate"]


def network_at(network: PhaseNetwork, ratio: Any, q_fixed: Any) -> PhaseNetwork:
    """``network`` with the per-node ratios ``ratio`` (``(n,)``: each node's feeding
    element's voltage ratio, the regulators' at other taps) and fixed reactive injections
    ``q_fixed`` (``(n,)`` p.u., the capacitors in other states): ``t``'s row of each node
    scaled by ``(ratio / network.ratio)^2`` and ``regulators`` read at the new ratios. The
    rest (``ac_vm_pu`` included: OpenDSS's solve of the file) is the network's own."""
    r = np.asarray(ratio, dtype=float).reshape(-1)
    q = np.asarray(q_fixed, dtype=float).reshape(-1)
    n = network.n_nodes
    if r.shape != (n,) or q.shape != (n,) or not (np.all(np.isfinite(r)) and np.all(r > 0)
                                                  and np.all(np.isfinite(q))):
        raise NetworkError(f"network_at({network.name!r}): ratio and q_fixed need {n} finite "
                           f"values (ratios positive), got {r.shape} and {q.shape}")
    scale = (r / network.ratio) ** 2
    t = sp.csr_matrix(sp.diags(scale) @ network.t)
    first = {e: k for k, e in reversed(list(enumerate(network.edge)))}
    regs = tuple((name, float(r[first[name]])) for name, _ in network.regulators)
    return dataclasses.replace(network, ratio=r, t=t, q_fixed=q, regulators=regs)


class _Controls:
    """The regulators' and capacitors' state of a :class:`DssFlow`'s circuit, and what it
    makes of the model's ratios and fixed injections."""

    def __init__(self, flow: DssFlow) -> None:
        dss, net = flow._dss, flow.network
        self.flow = flow
        rc = dss.RegControls
        regs = []
        ok = rc.First()
        while ok:
            regs.append((rc.Name().lower(), f"transformer.{rc.Transformer().lower()}"))
            ok = rc.Next()
        self.regulators = tuple(name for name, _ in regs)
        transformers = sorted({t for _, t in regs})
        self._windings = {t: self._winding_taps(t) for t in transformers}
        names = net.node_names()
        self._nodes: list[tuple[int, str, int, int]] = []  # node, transformer, wdg child, parent
        for k, edge in enumerate(net.edge):
            if edge not in self._windings:
                continue
            dss.Circuit.SetActiveElement(edge)
            buses = [b for b, _ in _terminals(dss)]
            bus = names[k].rpartition(".")[0]
            up = net.buses[net.node_bus[net.parent[k]]]
            child = int(net.node_half[k]) if len(buses) == 3 else buses.index(bus)
            self._nodes.append((k, edge, child, buses.index(up)))
        self.capacitors = tuple(n.lower() for n in dss.Capacitors.AllNames()
                                if n and n.lower() != "none")
        self._kv = dict(zip(net.buses, net.kv_base_ln.tolist(), strict=True))
        self._maps: dict[str, dict[int, tuple[int, int]]] = {}
        self._index: dict[tuple[str, tuple[int, int]], int] = {}
        for k, name in enumerate(names):
            bus, _, node = name.rpartition(".")
            key = (int(net.node_phase[k]), int(net.node_half[k]))
            self._maps.setdefault(bus, {})[int(node)] = key
            self._index[(bus, key)] = k
        self._base_states = self.states()
        self._base_q = self._capacitor_q()

    def _winding_taps(self, transformer: str) -> np.ndarray:
        tr = self.flow._dss.Transformers
        tr.Name(transformer.split(".", 1)[1])
        out = []
        for w in range(1, int(tr.NumWindings()) + 1):
            tr.Wdg(w)
            out.append(float(tr.Tap()))
        return np.array(out)

    def taps(self) -> np.ndarray:
        """``(R,)`` each RegControl's tap position (``TapNumber``, steps from neutral)."""
        rc = self.flow._dss.RegControls
        out = []
        for name in self.regulators:
            rc.Name(name)
            out.append(int(rc.TapNumber()))
        return np.array(out, dtype=np.int64)

    def states(self) -> np.ndarray:
        """``(C,)`` the share of each capacitor's steps in service (0 .. 1)."""
        cap = self.flow._dss.Capacitors
        out = []
        for name in self.capacitors:
            cap.Name(name)
            st = list(cap.States())
            out.append(sum(st) / max(len(st), 1))
        return np.array(out)

    def ratio(self) -> np.ndarray:
        """The model's per-node ratios at the circuit's current taps."""
        net = self.flow.network
        r = np.array(net.ratio, dtype=float)
        now = {t: self._winding_taps(t) for t in self._windings}
        for k, t, child, up in self._nodes:
            base, cur = self._windings[t], now[t]
            r[k] = net.ratio[k] * (cur[child] / base[child]) / (cur[up] / base[up])
        return r

    def _capacitor_q(self) -> np.ndarray:
        """``(n,)`` the capacitors' reactive injections (p.u.) in their current states, as
        the reader puts them (:func:`~wdrmpc.network._dss_elements._capacitor_legs`)."""
        dss, net = self.flow._dss, self.flow.network
        q = np.zeros(net.n_nodes)
        for name in self.capacitors:
            dss.Circuit.SetActiveElement(f"capacitor.{name}")
            if not dss.CktElement.Enabled():
                continue
            for leg in _capacitor_legs(dss, f"capacitor.{name}", self._kv):
                if leg.bus not in self._maps:
                    continue
                try:
                    powers = _leg_powers(leg, self._maps[leg.bus])
                except NetworkError:
                    continue  # on a de-energised phase: left out, as the reader does
                for key, s in powers:
                    q[self._index[(leg.bus, key)]] -= s.imag / net.base_kva_phase
        return q

    def q_fixed(self) -> np.ndarray:
        """The model's fixed reactive injections with the capacitors in their current
        states."""
        net = self.flow.network
        if np.array_equal(self.states(), self._base_states):
            return np.array(net.q_fixed, dtype=float)
        out: np.ndarray = net.q_fixed + (self._capacitor_q() - self._base_q)
        return out


@dataclass(frozen=True, eq=False)
class ControlSchedule:
    """The regulators and capacitors of a feeder hour by hour, as :func:`operate` ran them.

    ``regulators`` (RegControl names) and ``taps`` ``(H, R)`` their tap positions (steps
    from neutral; OpenDSS's ``TapNumber``); ``capacitors`` and ``capacitor_states``
    ``(H, C)`` the share of each capacitor's steps in service; ``ratio`` and ``q_fixed``
    ``(H, n)`` the model's per-node ratios and fixed reactive injections at them;
    ``ac_vm_pu`` ``(H, n)`` and ``phasors`` the AC voltages (p.u.) OpenDSS solved with the
    controls acting (NaN where it did not converge: ``converged``); ``p_inj, q_inj``
    ``(H, n)`` the model's injections of each hour's forecast; ``initial_taps`` the taps
    of the base solve the first hour started from.
    """

    network: PhaseNetwork
    load_scale: np.ndarray
    regulators: tuple[str, ...]
    taps: np.ndarray
    initial_taps: np.ndarray
    capacitors: tuple[str, ...]
    capacitor_states: np.ndarray
    ratio: np.ndarray
    q_fixed: np.ndarray
    ac_vm_pu: np.ndarray
    phasors: np.ndarray
    p_inj: np.ndarray
    q_inj: np.ndarray
    converged: np.ndarray

    @property
    def hours(self) -> int:
        return int(self.load_scale.size)

    @property
    def tap_operations(self) -> np.ndarray:
        """``(R,)`` tap operations per regulator over the schedule: the steps moved between
        consecutive hours, ``sum_h |tap_h - tap_{h-1}|`` (the first hour's move from the
        base solve's taps not counted; :attr:`initial_taps` has them)."""
        out: np.ndarray = np.abs(np.diff(self.taps, axis=0)).sum(axis=0)
        return out

    @property
    def capacitor_switchings(self) -> np.ndarray:
        """``(C,)`` the times each capacitor's state changes between consecutive hours."""
        out: np.ndarray = (np.diff(self.capacitor_states, axis=0) != 0).sum(axis=0)
        return out

    def network_at(self, hour: int) -> PhaseNetwork:
        """The network at hour ``hour``'s taps and capacitor states."""
        h = self._hour(hour)
        return network_at(self.network, self.ratio[h], self.q_fixed[h])

    def operating_point(self, hour: int) -> OperatingPoint:
        """Hour ``hour``'s AC solve as an :class:`OperatingPoint` of :meth:`network_at`."""
        h = self._hour(hour)
        return OperatingPoint(self.phasors[h], self.p_inj[h], self.q_inj[h],
                              label=f"{self.network.name} hour {h} with its controls")

    def model(self, hour: int, *, at_operating_point: bool = False,
              loss_slope: bool = False) -> LinDist3Flow:
        """LinDist3Flow of hour ``hour``: on :meth:`network_at` (the hour's taps and
        states), linearised around balanced 1 p.u. phasors, or at the hour's own AC solve
        with ``at_operating_point`` (exact at the hour's forecast; ``loss_slope`` as
        :class:`LinDist3Flow` takes it)."""
        op = self.operating_point(hour) if at_operating_point or loss_slope else None
        return LinDist3Flow(self.network_at(hour), op, loss_slope=loss_slope)

    def apply(self, flow: DssFlow, hour: int) -> None:
        """Set ``flow``'s regulators to hour ``hour``'s taps and its capacitors to its
        states (they stay there: ``flow`` solves with its controls off), so that its
        solves are the hour's circuit (the AC check per period)."""
        h = self._hour(hour)
        dss = flow._dss
        rc = dss.RegControls
        for name, tap in zip(self.regulators, self.taps[h].tolist(), strict=True):
            rc.Name(name)
            rc.TapNumber(int(tap))
        cap = dss.Capacitors
        for name, share in zip(self.capacitors, self.capacitor_states[h].tolist(),
                               strict=True):
            cap.Name(name)
            n = len(list(cap.States()))
            on = int(round(share * n))
            cap.States([1] * on + [0] * (n - on))

    def _hour(self, hour: int) -> int:
        h = int(hour)
        if not 0 <= h < self.hours:
            raise NetworkError(f"hour {hour} is outside the schedule's 0 .. {self.hours - 1}")
        if not self.converged[h]:
            raise NetworkError(f"{self.network.name}: OpenDSS did not converge at hour {h} "
                               f"(load scale {self.load_scale[h]:g}); its taps are not known")
        return h


def operate(network: PhaseNetwork, load_scale: Any, *, nodes: Any = (), p_kw: Any = None,
            q_kvar: Any = None, tolerance: float = 1e-6) -> ControlSchedule:
    """Run the feeder's own RegControls and CapControls over an hour-by-hour forecast.

    Parameters
    ----------
    network : PhaseNetwork
        The feeder (its ``source`` file is compiled again, in an OpenDSS context of its own).
    load_scale : array_like, shape (H,)
        Each hour's multiplier of the file's nominal loads (e.g. :func:`daily_load_shape`
        times a scenario's ``load_scale``).
    nodes, p_kw, q_kvar : optional
        Devices' forecast injections (generation positive, kW and kvar, shape ``(H, k)``) at
        the model phase nodes ``nodes`` (``k`` of them), as constant-power elements
        (:class:`DssFlow`).
    tolerance : float
        OpenDSS's convergence tolerance (see :class:`DssFlow`).

    Each hour sets the loads and injections and solves in snapshot mode with ``ControlMode
    = STATIC`` (control iterations until the regulators' and capacitors' controls settle),
    from the taps and states the previous hour ended at; the first hour from those of the
    feeder's base solve.

    Raises
    ------
    NetworkError
        A load scale that is not finite and positive, injections of the wrong shape, or
        what :class:`DssFlow` raises.
    """
    scale = np.asarray(load_scale, dtype=float).reshape(-1)
    if scale.size == 0 or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise NetworkError(f"operate({network.name!r}): load_scale needs one finite positive "
                           f"value per hour, got {scale.tolist()[:5]}")
    flow = DssFlow(network, nodes, tolerance=tolerance)
    h_n, k = scale.size, flow.nodes.size
    shaped = []
    for name, x in (("p_kw", p_kw), ("q_kvar", q_kvar)):
        a = np.zeros((h_n, k)) if x is None else np.asarray(x, dtype=float)
        if a.shape != (h_n, k):
            raise NetworkError(f"operate({network.name!r}): {name} needs shape ({h_n}, {k}) "
                               f"(hours, nodes), got {a.shape}")
        shaped.append(a)
    p_dev, q_dev = shaped
    ctl = _Controls(flow)
    initial = ctl.taps()
    n = network.n_nodes
    out: dict[str, list[np.ndarray]] = {key: [] for key in (
        "taps", "caps", "ratio", "q_fixed", "vm", "v", "p", "q", "ok")}
    for h in range(h_n):
        vm = flow.solve_with_controls(p_dev[h], q_dev[h], scale[h])
        q_fixed = ctl.q_fixed()
        p, q = flow.injections(p_dev[h], q_dev[h], scale[h])
        out["taps"].append(ctl.taps())
        out["caps"].append(ctl.states())
        out["ratio"].append(ctl.ratio())
        out["q_fixed"].append(q_fixed)
        out["vm"].append(vm)
        out["v"].append(flow.phasors())
        out["p"].append(p)
        out["q"].append(q + (q_fixed - network.q_fixed))
        out["ok"].append(np.array(bool(np.all(np.isfinite(vm)))))
    return ControlSchedule(
        network=network, load_scale=scale, regulators=ctl.regulators,
        taps=np.array(out["taps"]).reshape(h_n, -1), initial_taps=initial,
        capacitors=ctl.capacitors,
        capacitor_states=np.array(out["caps"]).reshape(h_n, -1),
        ratio=np.array(out["ratio"]).reshape(h_n, n),
        q_fixed=np.array(out["q_fixed"]).reshape(h_n, n),
        ac_vm_pu=np.array(out["vm"]), phasors=np.array(out["v"]),
        p_inj=np.array(out["p"]), q_inj=np.array(out["q"]),
        converged=np.array(out["ok"], dtype=bool),
    )
