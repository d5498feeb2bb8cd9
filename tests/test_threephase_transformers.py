"""Delta-wye transformers in LinDist3Flow (FORMULATION section 10): a secondary phase's
flow is drawn from the two primary phases of its winding pair, checked against OpenDSS on
the IEEE 4-node test feeder (Dy step-down, unbalanced load, ``tests/feeders``)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from feeder_files import assert_exact_sensitivities, feeder_file, opendss_solve, require_feeders

dss = require_feeders()

from wdrmpc.network import LinDist3Flow, base_voltages, load_network  # noqa: E402

IEEE4 = feeder_file("ieee4_dy_unbalanced")


def _variant(tmp_path: Path, load: float = 1.0, primary_ft: float = 2000.0) -> Path:
    """The IEEE 4-node feeder with its loads times ``load`` and its primary line
    ``primary_ft`` long."""
    text = IEEE4.read_text()
    text = re.sub(r"kW=(\d+)", lambda m: f"kW={float(m.group(1)) * load:.6g}", text)
    text = text.replace("length=2000 units=ft", f"length={primary_ft:.6g} units=ft")
    path = tmp_path / f"ieee4_{load:g}_{primary_ft:g}.dss"
    path.write_text(text)
    return path


def _errors(path: Path) -> tuple[float, float]:
    """max |LinDist3Flow - OpenDSS| (p.u.) on the primary (source, n2), the secondary."""
    df = base_voltages(load_network(f"dss:{path}"))
    err = (df["lindistflow"] - df["ac"]).abs()
    primary = err[[n.startswith(("sourcebus.", "n2.")) for n in err.index]]
    secondary = err[[n.startswith(("n3.", "n4.")) for n in err.index]]
    return float(primary.max()), float(secondary.max())


def _line1_power(path: Path) -> np.ndarray:
    """OpenDSS: the complex power (kVA) per phase into the primary line at the source."""
    opendss_solve(path)
    dss.Circuit.SetActiveElement("line.line1")
    pw = np.asarray(dss.CktElement.Powers(), dtype=float)
    return pw[0:6:2] + 1j * pw[1:6:2]


def test_the_file_is_the_ieee_4_node_feeder() -> None:
    df = base_voltages(load_network(f"dss:{IEEE4}"))
    # the published node-4 voltages, 2157, 1936, 1849 V on the 2401.8 V base
    np.testing.assert_allclose(df.loc[["n4.1", "n4.2", "n4.3"], "ac"],
                               np.array([2157, 1936, 1849]) / 2401.8, atol=1.5e-3)


def test_primary_phase_flows_are_the_winding_pairs(tmp_path) -> None:
    """The lossless model's flows on the primary line are OpenDSS's within its losses
    (1.4 % of the load at a quarter load, its reactive losses more); charging each primary
    phase with its own secondary phase, as before, is 15-30 % off on every phase."""
    path = _variant(tmp_path, load=0.25)
    net = load_network(f"dss:{path}")
    op = LinDist3Flow(net)
    p, q = op.flows(*op.base_injections)
    k = [net.node_names().index(f"n2.{i}") for i in (1, 2, 3)]
    model = (p[k] + 1j * q[k]) * net.base_kva_phase
    ref = _line1_power(path)
    # the reactive power differs by the transformer's reactive losses (6 % reactance)
    assert np.abs(model - ref).max() / np.abs(ref).min() < 0.1
    np.testing.assert_allclose(model.real, ref.real, rtol=0.04)
    own = np.array([1275, 1800, 2375]) * 0.25  # kW of each secondary phase's load
    assert np.abs(own - ref.real).min() / ref.real.max() > 0.1
    # the transformer conserves the flow: the primary carries the secondary's total
    s_sec = p[[net.node_names().index(f"n3.{i}") for i in (1, 2, 3)]].sum()
    assert p[k].sum() == pytest.approx(s_sec, rel=1e-12)


def test_ieee_4_node_primary_within_the_target() -> None:
    primary, secondary = _errors(IEEE4)
    assert primary <= 0.005
    # the secondary at the full load (phase c at 0.77 p.u., 125 % of its winding's rating):
    # LinDist3Flow's lossless, flat-voltage linearisation, not the winding map, is 0.08 off
    assert 0.05 < secondary < 0.1


@pytest.mark.parametrize(("load", "primary_ft", "primary_max", "secondary_max"), [
    (0.25, 2000.0, 0.001, 0.005),
    # a 4-mile primary: charging each phase with its own secondary phase put the primary
    # 0.0091 p.u. off; with the winding pairs 0.0024
    (0.25, 21120.0, 0.005, 0.0075),
])
def test_dy_feeder_within_the_target_at_lighter_loads(tmp_path, load, primary_ft,
                                                      primary_max, secondary_max) -> None:
    primary, secondary = _errors(_variant(tmp_path, load, primary_ft))
    assert primary <= primary_max
    assert secondary <= secondary_max


def test_solve_and_sensitivities_are_the_recursion_behind_a_dy_transformer() -> None:
    from test_threephase import _dense_reference

    net = load_network(f"dss:{IEEE4}")
    op = LinDist3Flow(net)
    p, q = op.base_injections
    assert net.up.count_nonzero() > net.n_nodes - 3  # two parent phases per secondary one
    np.testing.assert_allclose(op.squared(p, q), _dense_reference(net, p, q), atol=1e-12)
    nodes = np.array([net.node_names().index(n) for n in ("n4.1", "n3.3", "n2.2")])
    kp, kq = assert_exact_sensitivities(op, p, q, nodes)
    # phase a's load (pf 0.85) lowers both primary phases of its winding pair (a, c: Dy1),
    # phase b (the mutual coupling only) a fifth as much: before, phase c was as little
    prim = [net.node_names().index(f"n2.{i}") for i in (1, 2, 3)]
    k = kp[prim, 0] + np.tan(np.arccos(0.85)) * kq[prim, 0]
    assert min(k[0], k[2]) > 0.4 * max(k[0], k[2]) > 0
    assert abs(k[1]) < 0.25 * min(k[0], k[2])
