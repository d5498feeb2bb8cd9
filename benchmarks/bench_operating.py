"""LinDist3Flow at an operating point, and the regulators and capacitors over a day.

    .venv/bin/python benchmarks/bench_operating.py [--feeders ieee13 ieee34 ...] [--repeat 3]

Per feeder (``wdrmpc[threephase]``; ``dy`` is the IEEE 4-node Dy test feeder of
``tests/feeders``), against OpenDSS at the taps and capacitor states of the base solve
(``DssFlow``, controls off: as the model assumes them):

- ``linearisation``: max |LinDist3Flow - OpenDSS| (p.u., over the covered nodes) at 0.5,
  1.0 and 1.2 times the loads, for the model around balanced 1 p.u. phasors and for the
  model built at OpenDSS's solve at 0.5, 1.0 and 1.2 times the loads
  (``DssFlow.operating_point``) and at the 1.0x solve with ``loss_slope``, and each
  operating-point model (without and with ``loss_slope``) at 0.9 and 1.1 times its own
  load; ``dy`` also splits primary and secondary; ``NAME-pq`` is the feeder with every
  load constant power;
- ``build``: the operator's build time with and without the operating point (best of
  ``--repeat``, in one run) and the operating point's solve;
- ``ablation`` (``--ablation``): at 0.5x and 1.2x, the 1.0x operating-point model with the
  solve's ``Gamma`` alone (no offset ``e``), with ``e`` alone (balanced blocks), and both;
- ``day`` (``--day``): ``operate`` over the feeder's own daily load shape: tap operations
  per regulator, capacitor switchings, and per hour the max error of the model at the
  base solve's taps (frozen) and rebuilt at the hour's taps and states, against OpenDSS
  with its controls acting.
"""

from __future__ import annotations

import argparse
import time
import warnings
from typing import Any

import numpy as np

DY = "dss:tests/feeders/ieee4_dy_unbalanced.dss"


def _feeder(case: str) -> Any:
    """A feeder by name; ``dy`` the Dy test feeder, ``NAME-pq`` the feeder with every load
    constant power (``batchedit load..* model=1``)."""
    from wdrmpc.network import load_feeder
    from wdrmpc.network._opendss import FEEDER_COMMANDS, feeder_path, read_dss
    from wdrmpc.network._threephase import build_phase_network

    if case == "dy":
        return load_feeder(DY)
    if case.endswith("-pq"):
        name = case[:-3]
        return build_phase_network(read_dss(feeder_path(name), name, (
            *FEEDER_COMMANDS.get(name, ()), "batchedit load..* model=1")))
    return load_feeder(case)


def _err(model: Any, flow: Any, s: float, mask: np.ndarray | None = None) -> float:
    v = flow.solve(load_scale=s)
    p, q = flow.injections(load_scale=s)
    i = flow.network.dss_node_index
    d = np.abs(np.sqrt(np.maximum(model.squared(p, q), 0.0)) - v)
    return float(np.max(d[i] if mask is None else d[mask]))


def linearisation(case: str, repeat: int) -> None:
    from wdrmpc.network import DssFlow, LinDist3Flow
    net = _feeder(case)
    flow = DssFlow(net)
    scales = (0.5, 1.0, 1.2)
    t_op = time.perf_counter()
    ops = {s: flow.operating_point(load_scale=s) for s in scales}
    t_op = (time.perf_counter() - t_op) / len(scales)
    tb, to = float("inf"), float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        base = LinDist3Flow(net)
        tb = min(tb, time.perf_counter() - t)
        t = time.perf_counter()
        LinDist3Flow(net, ops[1.0])
        to = min(to, time.perf_counter() - t)
    models = {s: LinDist3Flow(net, ops[s]) for s in scales}
    lossy = {s: LinDist3Flow(net, ops[s], loss_slope=True) for s in scales}
    print(f"{case}: {net.n_nodes} phase nodes; build {tb * 1e3:.1f} ms balanced, "
          f"{to * 1e3:.1f} ms at an operating point (x{to / tb:.2f}); operating point's "
          f"solve {t_op * 1e3:.1f} ms")
    masks: list[tuple[str, np.ndarray | None]] = [("all", None)]
    if case == "dy":
        prim = np.array([n.split(".")[0] in ("sourcebus", "n2") for n in net.node_names()])
        masks = [("primary", prim), ("secondary", ~prim)]
    for label, mask in masks:
        print(f"| {case} {label} | load | balanced | at 0.5x | at 1.0x | at 1.2x | at 1.0x, "
              "loss slope |")
        for s in scales:
            row = [_err(base, flow, s, mask)] + [_err(models[s0], flow, s, mask)
                                                 for s0 in scales] + [
                _err(lossy[1.0], flow, s, mask)]
            print(f"| | {s}x | " + " | ".join(f"{x:.4f}" for x in row) + " |")
        print(f"| {case} {label} | operating point | at 0.9x it | at 1.1x it | loss slope at "
              "0.9x | loss slope at 1.1x | balanced at 0.9x | balanced at 1.1x |")
        for s0 in scales:
            row = [_err(m, flow, f * s0, mask) for m in (models[s0], lossy[s0], base)
                   for f in (0.9, 1.1)]
            print(f"| | {s0}x | " + " | ".join(f"{x:.4f}" for x in row) + " |")


def ablation(case: str) -> None:
    from wdrmpc.network import DssFlow, LinDist3Flow

    net = _feeder(case)
    flow = DssFlow(net)
    op = flow.operating_point(load_scale=1.0)
    plain = LinDist3Flow(net)
    gamma_only = LinDist3Flow(net, op)
    gamma_only._root = plain._root
    offset_only = LinDist3Flow(net, op)
    offset_only._m_p, offset_only._m_q = net.m_p, net.m_q
    offset_only._root = plain._root  # _offset is taken against the operator's own root
    offset_only._root = plain._root + offset_only._offset(op)
    for s in (0.5, 1.2):
        row = [_err(m, flow, s) for m in (plain, gamma_only, offset_only,
                                          LinDist3Flow(net, op))]
        print(f"{case} at {s}x from the 1.0x solve: balanced {row[0]:.4f}, Gamma only "
              f"{row[1]:.4f}, offset only {row[2]:.4f}, both {row[3]:.4f}")


def day(case: str) -> None:
    from wdrmpc.network import LinDist3Flow, daily_load_shape, load_feeder, operate

    net = load_feeder(case)
    shape = daily_load_shape(net)
    t = time.perf_counter()
    sched = operate(net, shape)
    wall = time.perf_counter() - t
    frozen = LinDist3Flow(net)
    i = net.dss_node_index
    print(f"{case}: operate over 24 h in {wall:.2f} s, converged {bool(sched.converged.all())}")
    print("tap operations:", dict(zip(sched.regulators, sched.tap_operations.tolist(),
                                      strict=True)))
    print("capacitor switchings:", dict(zip(sched.capacitors,
                                            sched.capacitor_switchings.tolist(), strict=True)))
    ef, er = [], []
    for h in range(sched.hours):
        s = shape[h]
        ac = sched.ac_vm_pu[h][i]
        v_f = np.sqrt(frozen.squared(net.p_fixed - s * net.p_load, net.q_fixed - s * net.q_load))
        v_r = np.sqrt(sched.model(h).squared(sched.p_inj[h], sched.q_inj[h]))
        ef.append(float(np.max(np.abs(v_f[i] - ac))))
        er.append(float(np.max(np.abs(v_r[i] - ac))))
        print(f"  hour {h:2d} load {s:.3f}: frozen {ef[-1]:.4f}, rebuilt {er[-1]:.4f}; AC "
              f"{ac.min():.4f}-{ac.max():.4f}; taps {sched.taps[h].tolist()}")
    print(f"{case}: max over the day frozen {max(ef):.4f}, rebuilt {max(er):.4f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--feeders", nargs="+", default=["ieee13", "ieee34", "ieee123", "dy",
                                                     "ieee9500"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--day", action="store_true", help="also run operate over the day")
    ap.add_argument("--ablation", action="store_true", help="also split Gamma and offset")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    for case in args.feeders:
        linearisation(case, args.repeat)
        if args.ablation:
            ablation(case)
        if args.day and case != "dy" and not case.endswith("-pq"):
            day(case)


if __name__ == "__main__":
    main()
