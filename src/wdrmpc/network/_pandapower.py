"""Read a radial :class:`Network` from a pandapower net or a SimBench grid code.

Conversion (docs/network.md, "pandapower and SimBench"):

* closed bus-bus switches merge buses (a merged bus keeps its lowest pandapower
  index); open switches and out-of-service elements drop out (an open line or
  transformer switch drops that branch);
* lines: ``(r_ohm_per_km + j x_ohm_per_km) * length_km / parallel`` in p.u. of the
  from-bus rated voltage; their charging and conductance, half at each end, become the
  Network's shunts (``g_shunt``, ``b_shunt``);
* two-winding transformers from their rated short-circuit impedance
  (``vk_percent``, ``vkr_percent``, ``sn_mva``, ``parallel``), referred to the low-
  voltage side as pandapower does; the magnetising branch (``pfe_kw``,
  ``i0_percent``) is included as shunts, half at each side (pandapower's pi model);
  the tap position enters through the ratio, which must be nominal (refused, or
  ``taps="neutral"``); the phase shift does not change voltage magnitudes in a radial
  network and is ignored;
* parallel branches between the same two (merged) buses are combined into one
  (admittances add);
* the ext_grid bus is the root; loads (``p_mw * scaling``) of merged buses add up.

The tree is built by :func:`wdrmpc.network._tree.build_network`. Every problem of the
net is collected into one :class:`~wdrmpc.errors.NetworkValidationError`.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from wdrmpc.errors import NetworkError
from wdrmpc.network._model import Network
from wdrmpc.network._tree import Branch, BranchSet, build_network
from wdrmpc.network._validate import Problems

__all__ = [
    "EXTRA_HINT",
    "SIMBENCH_MV_CODES",
    "bus_map",
    "from_pandapower",
    "load_pandapower_json",
    "load_simbench",
    "run_pandapower_loads_only",
    "simbench_net",
]

EXTRA_HINT = "install the optional extra: pip install 'wdrmpc[simbench]'"

#: The four SimBench MV grids the tests load.
SIMBENCH_MV_CODES = (
    "1-MV-rural--0-sw",
    "1-MV-semiurb--0-sw",
    "1-MV-urban--0-sw",
    "1-MV-comm--0-sw",
)

# element tables that LinDistFlow cannot represent (refused when in service)
_UNSUPPORTED = ("impedance", "trafo3w", "shunt", "ward", "xward", "dcline", "svc", "tcsc",
                "ssc", "vsc")
_RATIO_TOL = 1e-9


def _require(module: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise NetworkError(f"reading pandapower/SimBench grids needs the {module!r} package; "
                           f"{EXTRA_HINT}") from exc


#: code -> (pandapower net, time cached, its converted Network once asked for)
_NET_CACHE: dict[str, tuple[Any, float, Network | None]] = {}


def simbench_net(code: str) -> Any:
    """The pandapower net of a SimBench code (``simbench.get_simbench_net``), cached.

    The cache keeps the last few nets of this process (one MV grid is about 0.1 GB
    with its relative profiles); callers must not modify the net.
    """
    code = code.strip()
    if code in _NET_CACHE:
        return _NET_CACHE[code][0]
    sb = _require("simbench")
    _require("pandapower")
    try:
        codes = sb.collect_all_simbench_codes()
    except Exception:  # pragma: no cover - older simbench
        codes = None
    if codes is not None and code not in codes:
        import difflib

        close = difflib.get_close_matches(code, codes, n=5, cutoff=0.5)
        hint = f"; closest codes: {', '.join(close)}" if close else ""
        raise NetworkError(f"unknown SimBench code {code!r}{hint} "
                           "(see simbench.collect_all_simbench_codes())")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=FutureWarning)
        warnings.simplefilter("ignore", category=DeprecationWarning)
        net = sb.get_simbench_net(code)
    if len(_NET_CACHE) >= 4:
        oldest = min(_NET_CACHE, key=lambda k: _NET_CACHE[k][1])
        del _NET_CACHE[oldest]
    _NET_CACHE[code] = (net, time.monotonic(), None)
    return net


def load_simbench(code: str) -> Network:
    """``load_network("simbench:<code>")``: the SimBench grid ``code`` as a Network.

    Cached beside the net (a Network is immutable): the runner, the pre-flight check and
    the profile reader each ask for it, and converting a 10,000-node MV/LV grid takes
    seconds.
    """
    code = code.strip()
    net = simbench_net(code)
    entry = _NET_CACHE.get(code)
    if entry is not None and entry[2] is not None:
        return entry[2]
    network = from_pandapower(net, name=f"simbench:{code}", taps="neutral")
    if entry is not None:  # beside its net: evicted with it
        _NET_CACHE[code] = (entry[0], entry[1], network)
    return network


def load_pandapower_json(path: Any) -> Network:
    """``load_network("grid.json")``: a net saved with ``pandapower.to_json``."""
    from pathlib import Path

    file = Path(path)
    if not file.is_file():
        raise NetworkError(f"pandapower file {str(path)!r} does not exist")
    if file.is_dir():
        raise NetworkError(f"case {str(path)!r} is a folder, not a pandapower .json file")
    pp = _require("pandapower")
    not_a_net = (f"{file.name} is not a pandapower net: give a file written by "
                 "pandapower.to_json(net, path)")
    try:
        net = pp.from_json(str(file))
    except (AttributeError, KeyError, TypeError):  # valid JSON, but not pandapower's format
        raise NetworkError(not_a_net) from None
    except Exception as exc:
        raise NetworkError(f"{file.name}: cannot read the pandapower net: {exc}") from exc
    if not all(hasattr(net, t) for t in ("bus", "line", "ext_grid")):
        raise NetworkError(not_a_net)
    return from_pandapower(net, name=file.stem)


def _on(table: Any) -> Any:
    if "in_service" in table.columns:
        return table[table["in_service"].astype(bool)]
    return table


class _Merge:
    """Union-find over pandapower bus indices; the representative is the lowest index."""

    def __init__(self, buses: list[int]) -> None:
        self.up = {b: b for b in buses}

    def find(self, b: int) -> int:
        root = b
        while self.up[root] != root:
            root = self.up[root]
        while self.up[b] != root:
            self.up[b], b = root, self.up[b]
        return root

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            lo, hi = min(ra, rb), max(ra, rb)
            self.up[hi] = lo


def _in_service_buses(net: Any) -> list[int]:
    return sorted(int(b) for b in _on(net.bus).index)


def bus_map(net: Any, problems: Problems | None = None) -> dict[int, int]:
    """``{pandapower bus: node bus id}`` for every in-service bus (closed bus-bus switches
    merged onto their lowest index).

    A closed switch with an impedance is reported (into ``problems``, or raised with every
    other such switch) and merged as if ideal.
    """
    out = problems if problems is not None else Problems(str(getattr(net, "name", "") or ""))
    buses = _in_service_buses(net)
    merge = _Merge(buses)
    sw = net.switch
    if len(sw):
        bb = sw[(sw["et"] == "b") & sw["closed"].astype(bool)]
        for _, row in bb.iterrows():
            a, b = int(row["bus"]), int(row["element"])
            if a in merge.up and b in merge.up:
                if "z_ohm" in bb.columns and float(row.get("z_ohm", 0.0) or 0.0) > 0:
                    out.add("switch", "z_ohm", (a, b),
                            f"switch {row.name} (bus {a}-{b}) is closed with z_ohm = "
                            f"{row['z_ohm']:g}; only ideal (z_ohm = 0) switches are supported")
                merge.union(a, b)
    if problems is None:
        out.raise_any()
    return {b: merge.find(b) for b in buses}


def _open_branch_switches(net: Any, et: str) -> set[int]:
    return set(_open_ends(net, et))


def _open_ends(net: Any, et: str) -> dict[int, set[int]]:
    """``{element: buses at which an open switch disconnects it}``."""
    sw = net.switch
    out: dict[int, set[int]] = {}
    if not len(sw):
        return out
    opened = sw[(sw["et"] == et) & ~sw["closed"].astype(bool)]
    for bus, elem in zip(opened["bus"].to_numpy(dtype=int), opened["element"].to_numpy(dtype=int),
                         strict=True):
        out.setdefault(int(elem), set()).add(int(bus))
    return out


def _line_branches(
    net: Any, bmap: dict[int, int], sn_mva: float, source: str, shunt: dict[int, complex]
) -> list[Branch]:
    out: list[Branch] = []
    omega = 2.0 * np.pi * float(getattr(net, "f_hz", 50.0) or 50.0)
    open_at = _open_ends(net, "l")
    vn = net.bus["vn_kv"]
    for idx, ln in _on(net.line).iterrows():
        k = int(idx)
        f, t = int(ln["from_bus"]), int(ln["to_bus"])
        if f not in bmap or t not in bmap:
            continue
        par = float(ln.get("parallel", 1) or 1)
        length = float(ln["length_km"])
        r_ohm = float(ln["r_ohm_per_km"]) * length / par
        x_ohm = float(ln["x_ohm_per_km"]) * length / par
        z_base = float(vn[f]) ** 2 / sn_mva
        z = complex(r_ohm, x_ohm) / z_base
        # pi model: half of the charging (and conductance) at each end, p.u.
        c_nf = float(ln.get("c_nf_per_km", 0.0) or 0.0)
        g_us = float(ln.get("g_us_per_km", 0.0) or 0.0)
        y_half = complex(g_us * 1e-6, omega * c_nf * 1e-9) * length * par * z_base / 2.0
        opened = open_at.get(k, set())
        # thermal rating S = sqrt(3) vn max_i_ka per parallel line (MVA); NaN: unrated
        i_max = float(ln.get("max_i_ka", np.nan) or np.nan)
        rating = np.sqrt(3.0) * float(vn[f]) * i_max * par
        if not opened:
            out.append(Branch(bmap[f], bmap[t], z.real, z.imag, f"line {k} (bus {f}-{t})",
                              rating_mva=rating))
            for b in (bmap[f], bmap[t]):
                shunt[b] = shunt.get(b, 0j) + y_half
        elif (f in opened) != (t in opened):
            # open at one end only: the line stays energised from the other end, whose
            # bus sees the line's input admittance y/2 + 1 / (z + 1 / (y/2))
            live = bmap[t] if f in opened else bmap[f]
            y_in = y_half + (1.0 / (z + 1.0 / y_half) if y_half != 0 else 0j)
            shunt[live] = shunt.get(live, 0j) + y_in
    return out


def _trafo_ratio(tr: Any) -> tuple[float, float]:
    """Rated voltages (hv, lv) with the tap position applied (pandapower's convention)."""
    vn_hv, vn_lv = float(tr["vn_hv_kv"]), float(tr["vn_lv_kv"])
    pos, neutral = tr.get("tap_pos"), tr.get("tap_neutral")
    step = tr.get("tap_step_percent")
    if pos is None or neutral is None or step is None:
        return vn_hv, vn_lv
    try:
        pos_f, neu_f, step_f = float(pos), float(neutral), float(step)
    except (TypeError, ValueError):
        return vn_hv, vn_lv
    if not (np.isfinite(pos_f) and np.isfinite(neu_f) and np.isfinite(step_f)):
        return vn_hv, vn_lv
    factor = 1.0 + (pos_f - neu_f) * step_f / 100.0
    if str(tr.get("tap_side", "hv")) == "lv":
        return vn_hv, vn_lv * factor
    return vn_hv * factor, vn_lv


def _trafo_branches(
    net: Any, bmap: dict[int, int], sn_mva: float, source: str, shunt: dict[int, complex],
    taps: str, out: Problems,
) -> list[Branch]:
    """The transformers as branches; one with a reported problem keeps its place in the
    tree with a stand-in impedance."""
    branches: list[Branch] = []
    if "trafo" not in net or not len(net.trafo):
        return branches
    opened = _open_branch_switches(net, "t")
    vn = net.bus["vn_kv"]
    for idx, tr in _on(net.trafo).iterrows():
        k = int(idx)
        hv, lv = int(tr["hv_bus"]), int(tr["lv_bus"])
        if k in opened or hv not in bmap or lv not in bmap:
            continue
        label = f"trafo {k} (bus {hv}-{lv})"
        vn_hv, vn_lv = _trafo_ratio(tr)
        ratio = (vn_hv / vn_lv) / (float(vn[hv]) / float(vn[lv]))
        if abs(ratio - 1.0) > _RATIO_TOL and taps == "neutral":
            warnings.warn(f"{source}: {label} at tap position {tr.get('tap_pos')} has ratio "
                          f"{ratio:.6g}; modelled at its neutral tap (ratio 1)", stacklevel=3)
            vn_hv, vn_lv = float(tr["vn_hv_kv"]), float(tr["vn_lv_kv"])
            ratio = (vn_hv / vn_lv) / (float(vn[hv]) / float(vn[lv]))
        if abs(ratio - 1.0) > _RATIO_TOL:
            out.add("trafo", "tap_pos", (hv, lv),
                    f"{source}: {label} has an off-nominal ratio {ratio:.6g} (rated "
                    f"{vn_hv:g}/{vn_lv:g} kV with tap position {tr.get('tap_pos')}, buses "
                    f"{float(vn[hv]):g}/{float(vn[lv]):g} kV); LinDistFlow has no transformer "
                    "ratios: set tap_pos = tap_neutral or the buses' vn_kv to the rated "
                    "voltages")
        par = float(tr.get("parallel", 1) or 1)
        sn = float(tr["sn_mva"])
        # pandapower: z in p.u. of the lv bus, (vn_lv / vn_lv_bus)^2 * sn_base / sn_trafo
        scale = (vn_lv / float(vn[lv])) ** 2 * sn_mva / sn
        z = float(tr["vk_percent"]) / 100.0 * scale
        r = float(tr["vkr_percent"]) / 100.0 * scale
        if not (np.isfinite(z) and np.isfinite(r)) or r > z:
            out.add("trafo", "vk_percent, vkr_percent", (hv, lv),
                    f"{source}: {label} has vkr_percent > vk_percent or NaN values")
            z, r, par = float(np.sqrt(2.0)), 1.0, 1.0  # a stand-in: r = x = 1, not reported again
        x = float(np.sqrt(z * z - r * r))
        branches.append(Branch(bmap[hv], bmap[lv], r / par, x / par, label,
                               rating_mva=sn * par))
        # magnetising admittance as pandapower computes it, split half/half (pi model)
        base = float(vn[lv]) ** 2 / sn_mva / vn_lv**2
        pfe_mw = float(tr.get("pfe_kw", 0.0) or 0.0) / 1000.0
        i0_mva = float(tr.get("i0_percent", 0.0) or 0.0) / 100.0 * sn
        g_m = pfe_mw * base
        b_m = -np.sqrt(max(i0_mva**2 - pfe_mw**2, 0.0)) * base
        for b in (bmap[hv], bmap[lv]):
            shunt[b] = shunt.get(b, 0j) + complex(g_m, b_m) * par / 2.0
    return branches


def _combine_parallel(branches: list[Branch], source: str, out: Problems) -> list[Branch]:
    """One branch per bus pair: admittances of parallel branches add. A branch between
    two buses that closed switches merge is reported and left out (it changes nothing in
    the tree); a parallel group with a zero impedance is reported and kept with a
    stand-in impedance."""
    groups: dict[tuple[int, int], list[Branch]] = {}
    for br in branches:
        if br.from_bus == br.to_bus:
            out.add("line", "bus", (br.from_bus,),
                    f"{source}: {br.label} connects buses that closed bus-bus switches merge "
                    f"into bus {br.from_bus} (a loop through a switch); open the switch or the "
                    "branch")
            continue
        key = (min(br.from_bus, br.to_bus), max(br.from_bus, br.to_bus))
        groups.setdefault(key, []).append(br)
    combined: list[Branch] = []
    for (a, b), grp in groups.items():
        if len(grp) == 1:
            combined.append(grp[0])
            continue
        labels = ", ".join(g.label for g in grp)
        label = f"{labels} in parallel (bus {a}-{b})"
        bad = [g.label for g in grp if g.r == 0 and g.x == 0]
        if bad:
            out.add("line", "r, x", (a, b), f"{source}: {bad[0]} has zero impedance")
            combined.append(Branch(a, b, 1.0, 1.0, label))  # a stand-in: reported once
            continue
        y = sum(1.0 / complex(g.r, g.x) for g in grp)
        z = 1.0 / y
        # parallel ratings add (NaN, unrated, where any of them is: no limit is known)
        rating = float(sum(g.rating_mva for g in grp))
        combined.append(Branch(a, b, float(z.real), float(z.imag), label, rating_mva=rating))
    return combined


def _refuse_unsupported(net: Any, source: str, out: Problems) -> None:
    for table in _UNSUPPORTED:
        if table in net and len(net[table]) and len(_on(net[table])):
            out.add(table, "in_service", (),
                    f"{source}: the net has in-service {table} elements "
                    f"(indices {sorted(int(i) for i in _on(net[table]).index)[:10]}); "
                    "LinDistFlow cannot represent them: set them out of service or remove them")


def _per_bus_sum(table: Any, bmap: dict[int, int], order: list[int], col: str) -> np.ndarray:
    node = {b: i for i, b in enumerate(order)}
    out = np.zeros(len(order))
    if table is None or not len(table):
        return out
    on = _on(table)
    scale = on["scaling"].to_numpy(dtype=float) if "scaling" in on.columns else 1.0
    vals = on[col].to_numpy(dtype=float) * scale
    for bus, v in zip(on["bus"].to_numpy(dtype=int), vals, strict=True):
        if int(bus) in bmap:
            out[node[bmap[int(bus)]]] += v
    return out


def from_pandapower(
    net: Any, name: str | None = None, *, taps: str = "refuse", shunts: bool = True
) -> Network:
    """Convert a pandapower net into a radial :class:`Network`.

    Parameters
    ----------
    net : pandapowerNet
        The net; it is not modified. Exactly one in-service ext_grid (its bus
        becomes the root).
    name : str, optional
        A label (default ``net.name`` or ``"pandapower"``).
    taps : {"refuse", "neutral"}, optional
        A transformer whose tap position gives an off-nominal ratio: refused
        (default), or modelled at its neutral tap with a warning naming it.
    shunts : bool, optional
        Keep line charging / conductance and transformer magnetising as the
        Network's ``g_shunt``, ``b_shunt`` (default; only the AC power flow uses
        them), or drop them.

    Returns
    -------
    Network
        ``bus_ids`` are pandapower bus indices (a merged bus keeps its lowest
        index); node order: the root, then the other buses in index order.
        ``base_mva = net.sn_mva``; impedances in p.u. of each node's rated voltage
        (``rated_kv = vn_kv``); ``base_kv`` is the most common rated voltage of the
        voltage-limited nodes. ``voltage_limited`` is False at the root and at the
        nodes at the root's rated voltage when the net has several voltage levels.
        Loads are ``p_mw * scaling``, ``q_mvar * scaling`` (constant power), summed
        over merged buses; generators are not part of a Network (see
        :func:`bus_map` to place them).

    Raises
    ------
    NetworkError
        An unknown ``taps`` option.
    NetworkValidationError
        (a :class:`NetworkError`) listing every problem of the net at once: no or
        several ext_grids, in-service elements LinDistFlow cannot represent
        (impedance, trafo3w, shunt, ward, xward, dcline, ...), off-nominal transformer
        ratios, merged buses of different rated voltages, loops or an island (naming
        pandapower bus indices), invalid values.
    """
    label = name or (str(getattr(net, "name", "") or "") or "pandapower")
    source = label
    if taps not in ("refuse", "neutral"):
        raise NetworkError(f"taps = {taps!r} must be 'refuse' or 'neutral'")
    out = Problems(label)
    _refuse_unsupported(net, source, out)
    bmap = bus_map(net, out)
    vn = net.bus["vn_kv"]
    for b, rep in bmap.items():
        if b != rep and float(vn[b]) != float(vn[rep]):
            out.add("switch", "vn_kv", (b, rep),
                    f"{source}: a closed switch merges bus {b} ({float(vn[b]):g} kV) "
                    f"into bus {rep} ({float(vn[rep]):g} kV)")
    ext = _on(net.ext_grid)
    if len(ext) != 1:
        out.add("ext_grid", "bus", (), f"{source}: a radial feeder needs exactly one in-service "
                f"ext_grid, found {len(ext)}")
    root: int | None = None
    if len(ext):  # several: the tree is still checked from the first
        ext_bus = int(ext["bus"].iloc[0])
        if ext_bus not in bmap:
            out.add("ext_grid", "bus", (ext_bus,),
                    f"{source}: the ext_grid bus {ext_bus} is out of service")
        else:
            root = bmap[ext_bus]
    if not bmap:
        raise out.fatal("bus", "in_service", (), f"{source}: the net has no in-service bus")
    sn_mva = float(getattr(net, "sn_mva", 1.0) or 1.0)
    y_sh: dict[int, complex] = {}
    branches = (_line_branches(net, bmap, sn_mva, source, y_sh)
                + _trafo_branches(net, bmap, sn_mva, source, y_sh, taps, out))
    branches = _combine_parallel(branches, source, out)
    nodes = sorted(set(bmap.values()))
    first = nodes[0] if root is None else root  # no usable root (reported): no tree check
    order = [first] + [b for b in nodes if b != first]
    rated = np.array([float(vn[b]) for b in order])
    multi = np.unique(rated).size > 1
    limited = rated != rated[0] if multi else np.ones(len(order), dtype=bool)
    limited[0] = False
    levels, counts = np.unique(rated[limited] if limited.any() else rated, return_counts=True)
    base_kv = float(levels[np.argmax(counts)])
    load = net.load if "load" in net else None
    return build_network(
        BranchSet(
            name=label,
            source=source,
            bus_order=order,
            branches=branches,
            p_load=_per_bus_sum(load, bmap, order, "p_mw"),
            q_load=_per_bus_sum(load, bmap, order, "q_mvar"),
            base_kv=base_kv,
            base_mva=sn_mva,
            rated_kv=rated,
            voltage_limited=limited,
            g_shunt=np.array([y_sh.get(b, 0j).real for b in order]) if shunts else None,
            b_shunt=np.array([y_sh.get(b, 0j).imag for b in order]) if shunts else None,
        ),
        fix_hint="Open a switch or set a line out of service.",
        problems=out, root_known=root is not None,
    )


def run_pandapower_loads_only(net: Any, **kwargs: Any) -> Any:
    """pandapower's own AC power flow of ``net`` with every generator off (a deep copy).

    Returns the copy after ``pandapower.runpp`` (``res_bus.vm_pu``, ``_ppc``).
    """
    pp = _require("pandapower")
    import copy

    work = copy.deepcopy(net)
    for table in ("sgen", "gen", "storage"):
        if table in work and len(work[table]):
            work[table]["in_service"] = False
    pp.runpp(work, **kwargs)
    return work

