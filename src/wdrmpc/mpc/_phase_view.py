"""The stage-2 spec of a scenario on a three-phase feeder (docs/network.md).

:func:`phase_view` places the scenario's devices on the feeder's phase nodes (a device
on ``phase = "a" | "b" | "c"``) or on a balanced injection node of its bus (``"abc"``)
and returns a :class:`PhaseView`, the feeder as :func:`~wdrmpc.mpc.build_spec` reads a
grid (:class:`GridSource`): its :class:`~wdrmpc.mpc.PhaseGrid` (LinDist3Flow over the
spec's nodes), the loads per node in MW, the devices' nodes and LinDist3Flow's
sensitivity columns. :class:`TreeSource` is a single-phase network's, and
:func:`grid_source` the one place that chooses between the two.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import scipy.sparse as sp

from wdrmpc.config import ScenarioConfig, bus_key
from wdrmpc.errors import ConfigError
from wdrmpc.families import Branches, PhaseBranches, PhaseBus, Readout
from wdrmpc.mpc._family_rows import place_rows, row_sensitivities
from wdrmpc.mpc._grid import GridModel, PhaseGrid, TreeGrid
from wdrmpc.mpc._phase import PhaseSpec
from wdrmpc.mpc._phase_flows import phase_branches
from wdrmpc.network import PhaseNetwork

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from wdrmpc.network import Network

__all__ = ["GridSource", "PhaseView", "TreeSource", "check_single_phase",
           "feedback_voltage_shift", "grid_source", "phase_view"]

_LETTER = {1: "a", 2: "b", 3: "c"}
_SECTIONS = (("generators", "generator"), ("pv", "pv"), ("stations", "station"))


def check_single_phase(config: ScenarioConfig, network: Network) -> None:
    """A single-phase network has no phases to choose and numbers its buses: every device
    keeps ``"abc"`` and a bus number."""
    for section, what in _SECTIONS:
        for item in getattr(config, section):
            if isinstance(item.bus, str):
                raise ConfigError(
                    f"{what} at bus {item.bus!r}: a bus name, but case {config.case!r} is a "
                    "single-phase network that numbers its buses; set bus to a number")
            if item.phase != "abc":
                raise ConfigError(
                    f"{what} at bus {item.bus}: phase = {item.phase!r}, but case "
                    f"{config.case!r} is a single-phase network; leave phase out (it is "
                    "'abc') or use a three-phase feeder (ieee13, ieee34, ieee123, dss:<path>)")


def feedback_voltage_shift(m_st: np.ndarray, k_min: np.ndarray, k_max: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """``(H, L)`` shifts of the upper and lower voltage rows that keep the battery feedback
    ``-M_st K e`` (``K e`` within ``[k_min, k_max]`` per slot and station) inside the limits,
    for sensitivities of either sign: ``min`` and ``max`` over the box of ``M_st K e``."""
    pos, neg = np.maximum(m_st, 0.0), np.minimum(m_st, 0.0)
    return k_min @ pos.T + k_max @ neg.T, k_max @ pos.T + k_min @ neg.T


class GridSource(Protocol):
    """What :func:`~wdrmpc.mpc.build_spec` reads of a grid: its model, the loads per
    node (MW, MVAr, before ``grid.load_scale``), the devices' nodes, the sensitivity
    columns of the units' nodes, the fixed injections, and the source voltage if the grid
    sets it (a feeder's own; None: the config's ``grid.v0_pu``)."""

    @property
    def grid(self) -> GridModel: ...
    @property
    def p_load(self) -> np.ndarray: ...
    @property
    def q_load(self) -> np.ndarray: ...
    @property
    def v0(self) -> float | None: ...

    def device_nodes(self, items: Sequence[Any]) -> np.ndarray: ...
    def voltage_sensitivity_to(self, nodes: ArrayLike, v0: float = 1.0
                               ) -> tuple[np.ndarray, np.ndarray]: ...
    def shunt_injections(self, v0: float = 1.0) -> tuple[np.ndarray, np.ndarray]: ...


def _pad(a: np.ndarray, readouts: tuple[Readout, ...]) -> np.ndarray:
    """``a`` over the grid's nodes, then zeros for the declared rows (no load, no
    injection)."""
    extra = sum(r.size for r in readouts)
    return np.r_[np.asarray(a), np.zeros(extra)] if extra else np.asarray(a)


@dataclass(frozen=True, eq=False)
class TreeSource:
    """A single-phase :class:`~wdrmpc.network.Network` as a :class:`GridSource` and as the
    :class:`~wdrmpc.families.RowSource` the network families declare their rows from
    (its branches; no phases), with the rows they declare (the ``thermal`` family's branch
    flows, from the ``[grid]`` settings; :func:`~wdrmpc.mpc.place_rows`): spec nodes after
    the network's, without loads or injections."""

    network: Network
    readouts: tuple[Readout, ...] = ()

    @property
    def grid(self) -> TreeGrid:
        return TreeGrid.from_network(self.network, self.readouts)

    @property
    def n_base(self) -> int:
        return int(self.network.n_nodes)

    def branches(self) -> Branches:
        """The tree's branches: the lossless flow map and the ratings."""
        net = self.network
        return Branches(parent=np.asarray(net.parent), below=net.path_matrix_sparse(),
                        rating_mva=net.rating_mva)

    def phase_buses(self) -> tuple[PhaseBus, ...]:
        """None: a single-phase tree has no phases."""
        return ()

    def phase_branches(self) -> None:
        """None: a tree's branches are :meth:`branches`."""
        return None

    @property
    def p_load(self) -> np.ndarray:
        return _pad(self.network.p_load, self.readouts)

    @property
    def q_load(self) -> np.ndarray:
        return _pad(self.network.q_load, self.readouts)

    @property
    def v0(self) -> None:
        return None

    def device_nodes(self, items: Sequence[Any]) -> np.ndarray:
        """The node of each device's bus."""
        return self.network.node_indices([i.bus for i in items])

    def voltage_sensitivity_to(self, nodes: ArrayLike, v0: float = 1.0
                               ) -> tuple[np.ndarray, np.ndarray]:
        """The network's voltage sensitivities, then each declared row's (its reading per
        MW and per MVAr injected at ``nodes``)."""
        m_r, m_x = self.network.voltage_sensitivity_to(nodes, v0)
        if not self.readouts:
            return m_r, m_x
        cols = np.asarray(nodes, dtype=np.int64).reshape(-1)
        r_r, r_x = row_sensitivities(self.readouts, m_r, m_x, cols)
        return np.vstack([m_r, r_r]), np.vstack([m_x, r_x])

    def shunt_injections(self, v0: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        p, q = self.network.shunt_injections(v0)
        return _pad(p, self.readouts), _pad(q, self.readouts)


def grid_source(network: Network | PhaseNetwork, config: ScenarioConfig) -> GridSource:
    """The grid ``build_spec`` reads: a feeder's :class:`PhaseView` (LinDist3Flow), or a
    single-phase network's :class:`TreeSource` (LinDistFlow), after checking that its
    devices name no phase and no bus by name; either with the rows every declaring
    network family places on it (:func:`~wdrmpc.mpc.place_rows`)."""
    if isinstance(network, PhaseNetwork):
        view = phase_view(network, config)
        return dataclasses.replace(view, readouts=place_rows(view, config.grid, view.n_base))
    check_single_phase(config, network)
    tree = TreeSource(network)
    return TreeSource(network, place_rows(tree, config.grid, tree.n_base))


@dataclass(frozen=True, eq=False)
class PhaseView:
    """A three-phase feeder over the spec's nodes, as ``build_spec`` reads a grid, and the
    :class:`~wdrmpc.families.RowSource` the network families declare their rows from (its
    three-phase buses; no single-phase branches), with the rows they declare."""

    name: str
    #: the grid's nodes' loads in MW and MVAr (none at a balanced node)
    base_p_load: np.ndarray
    base_q_load: np.ndarray
    phases: PhaseSpec
    #: (bus, phase) -> spec node of every device; a bus is its number where its OpenDSS
    #: name is a whole number, else its name (lower case), as the config holds it
    device_node: dict[tuple[int | str, str], int]
    base_p_fixed_mw: np.ndarray
    base_q_fixed_mvar: np.ndarray
    #: the feeder's source voltage (p.u.)
    v0: float
    #: the three-phase buses with unbalance rows
    buses: tuple[PhaseBus, ...] = ()
    readouts: tuple[Readout, ...] = ()
    #: ``grid.load_scale``: the loads the angles are linearised at, as the magnitudes are
    load_scale: float = 1.0

    @property
    def grid(self) -> PhaseGrid:
        return PhaseGrid(phases=self.phases, readouts=self.readouts)

    @property
    def n_base(self) -> int:
        return int(self.base_p_load.size)

    def branches(self) -> None:
        """None: a phase grid's branches are :meth:`phase_branches`."""
        return None

    def phase_branches(self) -> PhaseBranches:
        """The feeder's branch phases, their ratings and LinDist3Flow's flows through
        them (:func:`~wdrmpc.mpc._phase_flows.phase_branches`)."""
        return phase_branches(self.phases.network, self.phases.spread)

    def phase_buses(self) -> tuple[PhaseBus, ...]:
        return self.buses

    def phase_angles(self, nodes: np.ndarray) -> tuple[np.ndarray, ...]:
        """The reference phasors and angle map of phase ``nodes`` the LVUR and VUF rows
        read (``families.PhasorSource``; :func:`~wdrmpc.mpc.angle_sensitivities`)."""
        from wdrmpc.mpc._phasors import angle_sensitivities

        return angle_sensitivities(self.phases, nodes, self.load_scale)

    @property
    def p_load(self) -> np.ndarray:
        return _pad(self.base_p_load, self.readouts)

    @property
    def q_load(self) -> np.ndarray:
        return _pad(self.base_q_load, self.readouts)

    @property
    def n_nodes(self) -> int:
        return int(self.p_load.size)

    def device_nodes(self, items: Sequence[Any]) -> np.ndarray:
        """The spec node of each device (a config item with ``bus`` and ``phase``)."""
        return np.array([self.device_node[(i.bus, i.phase)] for i in items], dtype=np.int64)

    def shunt_injections(self, v0: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The feeder's fixed injections (capacitors at 1 p.u., fixed generation), MW."""
        return (_pad(self.base_p_fixed_mw, self.readouts),
                _pad(self.base_q_fixed_mvar, self.readouts))

    def voltage_sensitivity_to(self, nodes: ArrayLike, v0: float = 1.0
                               ) -> tuple[np.ndarray, np.ndarray]:
        """``(n, C)`` p.u. per MW and per MVAr of injections at spec ``nodes``."""
        ph = self.phases
        cols_at = np.asarray(nodes, dtype=np.int64).reshape(-1)
        cols = ph.spread[:, cols_at].tocsc()  # (P, C)
        need = np.unique(cols.nonzero()[0])
        kp, kq = ph.operator().sensitivities(need)  # (P, len(need)), per p.u.
        sel = cols[need] / ph.mw_per_pu
        scale = 1.0 / (2.0 * ph.v_ref)[:, None]
        out = ph.readout
        m_r = np.asarray(out @ (np.asarray(kp @ sel) * scale))
        m_x = np.asarray(out @ (np.asarray(kq @ sel) * scale))
        if not self.readouts:
            return m_r, m_x
        r_r, r_x = row_sensitivities(self.readouts, m_r, m_x, cols_at)
        return np.vstack([m_r, r_r]), np.vstack([m_x, r_x])


def _bus_positions(net: PhaseNetwork) -> dict[int | str, int]:
    """A device's bus as the config holds it (the number, where the OpenDSS name is a whole
    number; else the name, lower case) -> bus position."""
    return {bus_key(b): i for i, b in enumerate(net.buses)}


def _device_phases(config: ScenarioConfig, net: PhaseNetwork
                   ) -> list[tuple[int | str, int, str]]:
    """(bus, bus position, phase) of every device, each checked against the bus."""
    positions = _bus_positions(net)
    out: list[tuple[int | str, int, str]] = []
    for section, what in _SECTIONS:
        for item in getattr(config, section):
            where = f"{what} at bus {item.bus}"
            if item.bus not in positions:
                raise ConfigError(f"{where}: feeder {net.name!r} has no bus {item.bus!r}")
            pos = positions[item.bus]
            at = np.flatnonzero(net.node_bus == pos)
            if np.any(net.node_half[at] != 0):
                raise ConfigError(f"{where}: bus {item.bus} is a split-phase secondary; place "
                                  "the device on a primary bus")
            present = "".join(_LETTER[int(p)] for p in net.node_phase[at])
            if not set(item.phase) <= set(present):
                raise ConfigError(
                    f"{where}: phase = {item.phase!r}, but bus {item.bus} has phase(s) "
                    f"{', '.join(present)} only; set phase to one of them")
            out.append((item.bus, pos, item.phase))
    return out


def _reference(net: PhaseNetwork, load_scale: float) -> np.ndarray:
    """``|V|`` per phase node at the feeder's fixed injections and its loads x ``load_scale``
    (LinDist3Flow), the point the magnitudes are linearised at."""
    from wdrmpc.network import lindist3flow

    return lindist3flow(net, net.p_fixed - load_scale * net.p_load,
                        net.q_fixed - load_scale * net.q_load)


def _three_phase_buses(net: PhaseNetwork) -> tuple[PhaseBus, ...]:
    """The buses with phases a, b and c (not split-phase), the source's excepted (its
    voltages are fixed), with their phase nodes: the buses a family may declare phase rows
    on (the unbalance rows)."""
    out = []
    for pos in range(1, net.n_buses):
        at = np.flatnonzero(net.node_bus == pos)
        if at.size == 3 and not np.any(net.node_half[at]) and net.parent[at[0]] >= 0:
            out.append(PhaseBus(name=str(net.buses[pos]), nodes=at.astype(np.int64)))
    return tuple(out)


def _readout(net: PhaseNetwork, balanced: list[tuple[int, int | str]]
             ) -> tuple[sp.csr_matrix, np.ndarray]:
    """``(n, P)`` and ``(n,)``: phase nodes read themselves, balanced injection nodes the
    mean of their bus."""
    n_p = net.n_nodes
    rows, cols = list(range(n_p)), list(range(n_p))
    vals = [1.0] * n_p
    for j, (pos, _) in enumerate(balanced):
        for k in np.flatnonzero(net.node_bus == pos):
            rows.append(n_p + j)
            cols.append(int(k))
            vals.append(1.0 / 3.0)
    n = n_p + len(balanced)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n_p)), np.zeros(n)


def phase_view(network: PhaseNetwork, config: ScenarioConfig) -> PhaseView:
    """The feeder over the grid's nodes for the scenario's devices (module docstring);
    without the declared rows (:func:`grid_source` places them)."""
    net = network
    n_p = net.n_nodes
    devices = _device_phases(config, net)
    balanced = sorted({(pos, bus) for bus, pos, ph in devices if ph == "abc"})
    node: dict[tuple[int | str, str], int] = {}
    rows, cols = list(range(n_p)), list(range(n_p))
    vals = [1.0] * n_p
    for j, (pos, bus) in enumerate(balanced):
        node[(bus, "abc")] = n_p + j
        for k in np.flatnonzero(net.node_bus == pos):
            rows.append(int(k))
            cols.append(n_p + j)
            vals.append(1.0 / 3.0)
    for bus, pos, ph in devices:
        if ph != "abc":
            at = np.flatnonzero((net.node_bus == pos) & (net.node_phase == " abc".index(ph)))
            node[(bus, ph)] = int(at[0])
    n = n_p + len(balanced)
    spread = sp.csr_matrix((vals, (rows, cols)), shape=(n_p, n))
    readout, offset = _readout(net, balanced)
    mw = net.base_kva_phase / 1000.0
    v_ref = _reference(net, config.grid.load_scale)
    pad = np.zeros(n - n_p)
    names = (*net.node_names(), *(f"{b}.abc" for _, b in balanced))
    return PhaseView(
        name=net.name, base_p_load=np.r_[net.p_load * mw, pad],
        base_q_load=np.r_[net.q_load * mw, pad], v0=float(net.v0[0]),
        phases=PhaseSpec(network=net, spread=spread, readout=readout, offset=offset,
                         v_ref=v_ref, mw_per_pu=mw, names=names),
        device_node=node, base_p_fixed_mw=np.r_[net.p_fixed * mw, pad],
        base_q_fixed_mvar=np.r_[net.q_fixed * mw, pad], buses=_three_phase_buses(net),
        load_scale=float(config.grid.load_scale),
    )
