"""The unbalance measures of the standards (PVUR, LVUR, VUF) on textbook phasors, and the
linearised complex voltages of LinDist3Flow (magnitudes and angles) against OpenDSS's
complex voltages at the base load of IEEE 13 (docs/network.md, "Voltage unbalance")."""

from __future__ import annotations

import numpy as np
import pytest

from wdrmpc.families import line_magnitudes, lvur, pvur, sequence_components, vuf
from wdrmpc.mpc import PhaseAngles, linear_phasors, nominal_angles
from wdrmpc.network import DssFlow, load_network

_H = np.exp(2j * np.pi / 3)
_BALANCED = np.array([1.0, _H**2, _H])  # a, b = a at -120 degrees, c at +120 degrees


def test_the_measures_read_the_standards_definitions() -> None:
    for f in (pvur, lvur, vuf):
        assert f(_BALANCED) == pytest.approx(0.0, abs=1e-15)
        assert f(1.05 * np.exp(0.3j) * _BALANCED) == pytest.approx(0.0, abs=1e-15)
    # NEMA MG1's example: line voltages 460, 467 and 450 V, mean 459, largest deviation 9
    ll = np.array([460.0, 467.0, 450.0])
    # three points with those distances, |A - B| = 460, |B - C| = 467, |C - A| = 450
    x = (450.0**2 - 467.0**2 + 460.0**2) / (2 * 460.0)
    c = x + 1j * np.sqrt(450.0**2 - x**2)
    v = np.array([0.0, 460.0, c]) - (460.0 + c) / 3  # any common shift: the same lines
    np.testing.assert_allclose(line_magnitudes(v), ll, rtol=1e-12)
    assert lvur(v) == pytest.approx(9.0 / 459.0, rel=1e-12)
    # a negative-sequence part of 2 % on a positive-sequence set: VUF 2 %, whatever the zero
    # sequence; PVUR of phase magnitudes sees the zero sequence, LVUR does not
    neg = 0.02 * np.exp(0.7j) * np.array([1.0, _H, _H**2])
    v0, v1, v2 = sequence_components(_BALANCED + neg + 0.01)
    assert abs(v1) == pytest.approx(1.0)
    assert abs(v2) == pytest.approx(0.02)
    assert abs(v0) == pytest.approx(0.01)
    assert vuf(_BALANCED + neg + 0.01) == pytest.approx(0.02, rel=1e-12)
    assert lvur(_BALANCED + neg + 0.01) == pytest.approx(lvur(_BALANCED + neg), rel=1e-12)
    assert pvur(_BALANCED + 0.01 * np.array([1.0, 0.0, 0.0])) > 0.0


def _ac_phasors(net) -> np.ndarray:
    """OpenDSS's complex phase voltages (p.u. of each bus's line-to-neutral base) of the
    feeder's base solve, per model node."""
    flow = DssFlow(net)
    flow.solve(load_scale=1.0)
    dss = flow._dss
    names = [n.lower() for n in dss.Circuit.AllNodeNames()]
    volts = np.asarray(dss.Circuit.AllBusVolts(), dtype=float).reshape(-1, 2)
    vc = volts[:, 0] + 1j * volts[:, 1]
    mag = np.asarray(dss.Circuit.AllBusMagPu(), dtype=float)
    pos = {n: i for i, n in enumerate(names)}
    at = np.array([pos[n] for n in net.dss_nodes])
    out = np.full(net.n_nodes, np.nan + 0j)
    out[np.asarray(net.dss_node_index)] = vc[at] / np.abs(vc[at]) * mag[at]
    return out


def _three_phase(net) -> tuple[list[str], np.ndarray]:
    names, nodes = [], []
    for b in range(1, net.n_buses):
        at = np.flatnonzero(net.node_bus == b)
        if at.size == 3 and not np.any(net.node_half[at]) and net.parent[at[0]] >= 0:
            names.append(net.buses[b])
            nodes.append(at[np.argsort(net.node_phase[at])])
    return names, np.array(nodes)


@pytest.fixture(scope="module")
def ieee13():
    net = load_network("ieee13")
    names, nodes = _three_phase(net)
    return net, names, nodes, linear_phasors(net)[nodes], _ac_phasors(net)[nodes]


def test_the_angles_are_linear_and_the_model_s_magnitudes_lindist3flow_s(ieee13) -> None:
    net, _, _, _, _ = ieee13
    rng = np.random.default_rng(0)
    p, q = rng.normal(size=(2, net.n_nodes)) * 0.01
    ang = PhaseAngles.of(net)
    np.testing.assert_allclose(ang.angles(2 * p, 2 * q), 2 * ang.angles(p, q), atol=1e-14)
    np.testing.assert_allclose(ang.angles(np.zeros(net.n_nodes), np.zeros(net.n_nodes)), 0.0)
    v = linear_phasors(net)
    from wdrmpc.network import lindist3flow

    np.testing.assert_allclose(np.abs(v), lindist3flow(net), atol=1e-14)
    assert np.all(np.abs(np.angle(v * np.exp(-1j * nominal_angles(net)))) < 0.2)


def test_the_model_s_phasors_and_measures_against_opendss_at_base_load(ieee13) -> None:
    """IEEE 13 at its base load: the linearised angles within 0.16 degrees of OpenDSS's
    relative to the bus's (its three phases'), and each measure of the model within its
    stated error of OpenDSS's at every three-phase bus (docs/network.md: PVUR 0.69, LVUR
    0.19, VUF 0.17 points, all at or below OpenDSS's: the model understates)."""
    _, names, _, lin, ac = ieee13
    assert not np.isnan(ac).any()
    rel = np.angle(lin / ac)
    assert np.abs(rel - rel.mean(axis=1, keepdims=True)).max() < np.deg2rad(0.16)
    for f, error in ((pvur, 0.0069), (lvur, 0.0019), (vuf, 0.0017)):
        model, real = f(lin), f(ac)
        assert np.abs(model - real).max() <= error, f.__name__
        assert (real - model).max() > 0.8 * error  # the stated error is the measured one
    # the numbers at bus 675 (OpenDSS): PVUR 4.90 %, LVUR 1.65 %, VUF 1.90 %
    k = names.index("675")
    assert pvur(ac[k]) == pytest.approx(0.0490, abs=5e-5)
    assert lvur(ac[k]) == pytest.approx(0.0165, abs=5e-5)
    assert vuf(ac[k]) == pytest.approx(0.0190, abs=5e-5)


def measured_errors(case: str) -> dict[str, tuple[float, float, float]]:
    """Per measure, over the three-phase buses of ``case`` at its base load: the largest
    ``|model - OpenDSS|``, the largest ``OpenDSS - model`` and the largest value by
    OpenDSS (the numbers of docs/network.md, "Voltage unbalance")."""
    net = load_network(case)
    _, nodes = _three_phase(net)
    lin, ac = linear_phasors(net)[nodes], _ac_phasors(net)[nodes]
    out = {}
    for f in (pvur, lvur, vuf):
        model, real = f(lin), f(ac)
        out[f.__name__] = (float(np.abs(model - real).max()), float((real - model).max()),
                           float(real.max()))
    return out


@pytest.mark.parametrize(("case", "stated"), [
    pytest.param("ieee123", {"pvur": 0.00221, "lvur": 0.00072, "vuf": 0.00072}),
    pytest.param("ieee9500", {"pvur": 0.0102, "lvur": 0.0041, "vuf": 0.00403},
                 marks=pytest.mark.slow),
])
def test_the_stated_errors_of_the_larger_feeders(case: str, stated: dict[str, float]) -> None:
    """The model's error of each measure at base load within the stated one, and the
    stated one measured (within 5 % of it); the model understates each."""
    for name, (err, under, _) in measured_errors(case).items():
        assert err <= stated[name], (name, err)
        assert err > 0.95 * stated[name] - 1e-5, (name, err)
        assert under == pytest.approx(err), name
