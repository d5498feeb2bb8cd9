"""Synthetic radial feeders for the scaling benchmark: ``k`` copies of a built-in on one root.

:func:`replicate` takes a scenario whose case is a single-feeder MATPOWER case (the
built-in ``paper-38bus``: ``case38si``) and hangs ``k`` copies of everything below the
root on the same root bus, each copy through its own copy of the root's outgoing lines:

* node count ``1 + k (n - 1)``: 38, 149, 593, 2,369 for ``k = 1, 4, 16, 64``;
* copy ``c`` (0-based) renumbers bus ``b`` to ``b + c * offset`` (``offset`` a power of
  ten above the largest bus number: 100 for ``case38si``), so copy 0 keeps the case's
  own numbers and ``k = 1`` is the case itself;
* every copy keeps its loads and line impedances, so with the root voltage fixed its
  LinDistFlow voltages are exactly those of the original feeder at the same injections
  (the copies share only the root); the root carries ``k`` times the load;
* the scenario's DGs and PV units are copied into every copy (``paper-38bus``: 3 DGs and
  5 PV units per copy, 192 and 320 at ``k = 64``), its charging stations into the first
  copies until ``max_stations`` are placed (at most 20 by default);
* the substation limits are the scenario's own: ``paper-38bus`` has ``p_min = 0`` (no
  reverse flow) and the default ``p_max = 1000 MW``, far above ``k x 3.7 MW x 0.81``
  even at ``k = 64`` (193 MW), so nothing needs scaling there; a finite ``p_max`` below
  ``k`` times the case's peak is scaled by ``k`` (and said in ``Feeder.scaled``).

With every PV unit on the same per-unit profile (the built-in data) and the decision
rule spreading the error evenly, the symmetric plan of ``k`` copies is ``k`` times the
single feeder's, so every size is as feasible as the 38-bus case.

:func:`write_feeder` writes the network as a MATPOWER ``.m`` file (per unit, MW loads,
no trailing unit conversions) and the scenario as a TOML beside it, so the ordinary
entry points read them: ``load_network(path)``, ``load_config(toml)``, ``wdrmpc check
feeder.toml``, ``wdrmpc run feeder.toml``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Feeder", "feeder_nodes", "replicate", "write_feeder", "write_matpower"]

#: Stations placed at most, over all copies (the issue's synthetic series).
MAX_STATIONS = 20


@dataclass(frozen=True)
class Feeder:
    """A replicated feeder: the network, its scenario and what was copied or scaled."""

    network: Any  # wdrmpc.network.Network
    config: Any  # wdrmpc.config.ScenarioConfig (case: the network's name until written)
    copies: int
    offset: int
    scaled: tuple[str, ...] = ()

    @property
    def n_nodes(self) -> int:
        """Nodes of the network (root included)."""
        return int(self.network.n_nodes)


def feeder_nodes(n_case: int, copies: int) -> int:
    """Node count of ``copies`` copies of an ``n_case``-node feeder on one root."""
    return 1 + copies * (n_case - 1)


def _offset(bus_ids: np.ndarray) -> int:
    return int(10 ** len(str(int(np.max(bus_ids)))))


def replicate(config: Any, network: Any, copies: int, *,
              max_stations: int = MAX_STATIONS) -> Feeder:
    """``copies`` copies of ``network`` below its root, with the scenario's devices copied.

    ``config`` is a :class:`wdrmpc.config.ScenarioConfig` on ``network`` (device buses are
    the case's bus numbers). Returns the new network and scenario; the scenario's
    ``case`` is left to :func:`write_feeder` (it names the written ``.m`` file).
    """
    from wdrmpc.network import Network

    if copies < 1:
        raise ValueError(f"copies = {copies} must be >= 1")
    n = int(network.n_nodes)
    bus = np.asarray(network.bus_ids, dtype=np.int64)
    parent = np.asarray(network.parent, dtype=np.int64)
    off = _offset(bus)
    below = np.arange(1, n)
    # node index of copy c's node j (j >= 1): 1 + c (n - 1) + (j - 1)
    new_bus = [bus[:1]]
    new_parent = [np.array([-1])]
    for c in range(copies):
        base = 1 + c * (n - 1)
        new_bus.append(bus[below] + c * off)
        p = parent[below]
        new_parent.append(np.where(p == 0, 0, base + p - 1))
    rep = lambda a: np.concatenate([np.asarray(a)[:1]] + [np.asarray(a)[1:]] * copies)  # noqa: E731
    kw: dict[str, Any] = {}
    for name in ("rated_kv", "voltage_limited", "g_shunt", "b_shunt"):
        val = getattr(network, name, None)
        if val is not None:
            kw[name] = rep(val)
    net = Network.from_arrays(
        np.concatenate(new_bus), np.concatenate(new_parent), rep(network.r), rep(network.x),
        rep(network.p_load), rep(network.q_load), base_kv=network.base_kv,
        base_mva=network.base_mva, name=f"{network.name}x{copies}", **kw)

    root = int(bus[0])
    moved = lambda item, c: dataclasses.replace(item, bus=int(item.bus) + c * off)  # noqa: E731
    for section in ("generators", "pv", "stations"):
        for item in getattr(config, section):
            if int(item.bus) == root:
                raise ValueError(f"{section} at the root bus {root} cannot be copied")
    gens = tuple(moved(g, c) for c in range(copies) for g in config.generators)
    pv = tuple(moved(u, c) for c in range(copies) for u in config.pv)
    stations = tuple(moved(s, c) for c in range(copies) for s in config.stations)
    stations = stations[:max_stations]
    scaled: list[str] = []
    grid = config.grid
    peak = float(np.sum(network.p_load)) * grid.load_scale
    if np.isfinite(grid.substation_p_max_mw) and grid.substation_p_max_mw < copies * peak:
        grid = dataclasses.replace(grid, substation_p_max_mw=grid.substation_p_max_mw * copies)
        scaled.append(f"grid.substation_p_max_mw x {copies}")
    if grid.substation_p_min_mw < 0:
        grid = dataclasses.replace(grid, substation_p_min_mw=grid.substation_p_min_mw * copies)
        scaled.append(f"grid.substation_p_min_mw x {copies}")
    cfg = dataclasses.replace(config, name=f"{config.name}-x{copies}", case=net.name,
                              generators=gens, pv=pv, stations=stations, grid=grid)
    return Feeder(network=net, config=cfg, copies=copies, offset=off, scaled=tuple(scaled))


def write_matpower(network: Any, path: str | Path) -> Path:
    """Write ``network`` as a MATPOWER case: p.u. impedances, MW/MVAr loads, one voltage.

    ``load_network(path)`` reads back the same network (same node order, bus numbers,
    impedances and loads). Shunts and several voltage levels are not written (the
    MATPOWER reader refuses them).
    """
    path = Path(path)
    bus = np.asarray(network.bus_ids)
    parent = np.asarray(network.parent)
    lines = [f"function mpc = {path.stem.replace('-', '_')}", "mpc.version = '2';",
             f"mpc.baseMVA = {float(network.base_mva)!r};", "mpc.bus = ["]
    for k in range(bus.size):
        btype = 3 if k == 0 else 1
        lines.append(f"\t{bus[k]}\t{btype}\t{float(network.p_load[k])!r}\t{float(network.q_load[k])!r}"
                     f"\t0\t0\t1\t1\t0\t{float(network.base_kv)!r}\t1\t1.1\t0.9;")
    lines += ["];", "mpc.gen = [",
              f"\t{bus[0]}\t0\t0\t10\t-10\t1\t{float(network.base_mva)!r}\t1\t10\t0"
              "\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0;", "];", "mpc.branch = ["]
    for k in range(1, bus.size):
        lines.append(f"\t{bus[parent[k]]}\t{bus[k]}\t{float(network.r[k])!r}\t{float(network.x[k])!r}"
                     "\t0\t0\t0\t0\t0\t0\t1\t-360\t360;")
    lines.append("];")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_feeder(feeder: Feeder, folder: str | Path) -> tuple[Path, Path]:
    """Write the feeder's ``.m`` case and its scenario TOML into ``folder``.

    Returns ``(toml, case)``; the TOML's ``case`` is the absolute path of the ``.m``.
    """
    from wdrmpc.config import dump_config

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    case = write_matpower(feeder.network, folder / f"{feeder.config.name}.m").resolve()
    toml = folder / f"{feeder.config.name}.toml"
    dump_config(dataclasses.replace(feeder.config, case=str(case)), toml)
    return toml, case


def simbench_mv_config(code: str, *, template: str = "simbench-mv-rural",
                       stations: int = 3) -> Any:
    """A scenario for a SimBench MV grid that has no built-in (``1-MV-urban--0-sw``: 144
    buses), made from the ``simbench-mv-rural`` built-in the same way:

    * its biomass and hydro plants are the DGs (``p_max`` their SimBench ``p_mw``,
      ``q`` limits +-half of it);
    * one PV unit per distinct SimBench PV profile, the largest unit of each (so the
      errors are distinct and correlated, as in the built-in);
    * ``stations`` charging stations at the buses of the largest of those PV units,
      sized as the built-in's;
    * the voltage limits and root set point from the grid's own bus table and ext_grid;
      time, risk, data (SimBench profiles on the built-in's date) and solver as the
      template.
    """
    from wdrmpc.config import GeneratorConfig, PVConfig, load_config
    from wdrmpc.data import dispatchable_units, simbench_year
    from wdrmpc.network import simbench_net

    base = load_config(template)
    case = f"simbench:{code}"
    gens = tuple(GeneratorConfig(bus=int(b), p_max_mw=float(p), q_min_mvar=-0.5 * float(p),
                                 q_max_mvar=0.5 * float(p), cost_per_mwh=30.0 + 2.0 * i)
                 for i, (b, _, p) in enumerate(dispatchable_units(case)))
    largest: dict[str, tuple[int, float]] = {}
    for bus, _typ, profile, p in simbench_year(case).sgen:
        if profile.startswith(("PV", "lv_")) and p > largest.get(profile, (0, 0.0))[1]:
            largest[profile] = (int(bus), float(p))
    units = sorted(largest.values(), key=lambda u: -u[1])
    gen_buses = {g.bus for g in gens}
    pv = tuple(PVConfig(bus=b, rating_mw=round(p, 4)) for b, p in units)
    st_buses = [b for b, _ in units if b not in gen_buses][:stations]
    st = tuple(dataclasses.replace(base.stations[i % len(base.stations)], bus=b)
               for i, b in enumerate(st_buses))
    net = simbench_net(code)
    mv = net.bus[net.bus.vn_kv < 100]
    grid = dataclasses.replace(base.grid, v_min_pu=float(mv.min_vm_pu.max()),
                               v_max_pu=float(mv.max_vm_pu.min()),
                               v0_pu=float(net.ext_grid.vm_pu.iloc[0]))
    return dataclasses.replace(base, name=f"simbench-{code}", case=case, generators=gens,
                               pv=pv, stations=st, grid=grid)
