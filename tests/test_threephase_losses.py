"""Series losses of LinDist3Flow's flows (FORMULATION section 10, ``sum r |I|^2``) and their
linearisation at an operating point, against OpenDSS's losses on the IEEE feeders. Not in
the plan yet: the numbers say how far the lossless import is off."""

from __future__ import annotations

import textwrap
import warnings

import numpy as np
import pytest

from feeder_files import ONE_PHASE, opendss_solve, require_feeders

dss = require_feeders()

from wdrmpc.network import LinDist3Flow, lindist3flow, load_feeder, load_network  # noqa: E402
from wdrmpc.network import _opendss as odss  # noqa: E402


def _feeder(name: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the IEEE feeders' voltage-dependent loads
        return load_feeder(name)


def _opendss_losses_kw(name: str) -> float:
    solved = opendss_solve(odss.feeder_path(name), *odss.FEEDER_COMMANDS.get(name, ()))
    return float(solved.Circuit.Losses()[0]) / 1e3


def test_one_phase_losses_are_r_s2_over_v2(tmp_path) -> None:
    path = tmp_path / "one.dss"
    path.write_text(textwrap.dedent(ONE_PHASE))
    net = load_network(f"dss:{path}")
    op = LinDist3Flow(net)
    p, q = op.base_injections
    lp, lq = op.losses(p, q)
    v = lindist3flow(net)
    names = net.node_names()
    zb = (12.47e3 / np.sqrt(3)) ** 2 / 1e6
    r, x = 0.8 / zb, 1.6 / zb  # 2 km of 0.4 + j0.8 ohm/km, p.u. on 1 MVA
    for node, s2 in (("a.2", 0.5**2 + 0.15**2), ("b.2", 0.2**2 + 0.05**2)):
        k = names.index(node)
        assert lp[k] == pytest.approx(r * s2 / v[k] ** 2, rel=1e-12)
        assert lq[k] == pytest.approx(x * s2 / v[k] ** 2, rel=1e-12)


def test_loss_gradient_is_the_derivative_at_the_operating_voltages() -> None:
    net = _feeder("ieee13")
    op = LinDist3Flow(net)
    p, q = op.base_injections
    v0 = lindist3flow(net)
    g_p, g_q = op.loss_gradient(p, q)
    assert np.all(g_p[net.root_nodes] == 0.0)
    for k in (10, 20, 30, net.n_nodes - 1):
        d = np.zeros(net.n_nodes)
        d[k] = 1e-4
        up, down = op.losses(p + d, q, v0)[0].sum(), op.losses(p - d, q, v0)[0].sum()
        assert g_p[k] == pytest.approx((up - down) / 2e-4, rel=1e-8)
        up, down = op.losses(p, q + d, v0)[0].sum(), op.losses(p, q - d, v0)[0].sum()
        assert g_q[k] == pytest.approx((up - down) / 2e-4, rel=1e-8)
    # a load further out costs more loss: the gradient of an injection is negative there
    assert g_p[net.node_names().index("675.1")] < g_p[net.node_names().index("632.1")] < 0


@pytest.mark.parametrize(("name", "low", "high"), [
    # measured 2026-12-25: -3.9 %, -5.1 %, and -4.6 % with IEEE 9500's 61.9 kW of
    # transformer no-load losses (OpenDSS's losses 112.4, 97.3 and 438.6 kW)
    ("ieee13", -0.06, -0.02), ("ieee123", -0.07, -0.03), ("ieee9500", -0.07, -0.03),
    # IEEE 34 misses the 10 % target (-11.6 %, OpenDSS's 273.5 kW), as docs/network.md says
    ("ieee34", -0.14, -0.10),
])
def test_losses_against_opendss_as_documented(name, low, high) -> None:
    net = _feeder(name)
    op = LinDist3Flow(net)
    model = op.losses(*op.base_injections)[0].sum() * net.base_kva_phase + net.no_load_kw
    ref = _opendss_losses_kw(name)
    assert low < model / ref - 1 < high
