"""Property tests of the path matrix and LinDistFlow on random radial networks."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from wdrmpc.network import Network, lindistflow


@st.composite
def radial_networks(draw: st.DrawFn, max_nodes: int = 25) -> Network:
    """A random tree: node j's parent is any earlier node, then nodes are shuffled."""
    n = draw(st.integers(min_value=2, max_value=max_nodes))
    seed = draw(st.integers(min_value=0, max_value=2**32 - 1))
    rng = np.random.default_rng(seed)
    parent_in_build = np.r_[-1, [rng.integers(0, j) for j in range(1, n)]]
    # random node order (root stays at index 0) so parents may come after children
    perm = np.r_[0, rng.permutation(np.arange(1, n))]  # perm[new] = old
    inv = np.empty(n, dtype=int)
    inv[perm] = np.arange(n)
    parent = np.array([-1] + [inv[parent_in_build[perm[k]]] for k in range(1, n)])
    r = np.r_[0.0, rng.uniform(1e-4, 5e-2, n - 1)]
    x = np.r_[0.0, rng.uniform(1e-4, 5e-2, n - 1)]
    bus_ids = rng.choice(np.arange(1, 10 * n), size=n, replace=False)
    return Network.from_arrays(
        bus_ids=bus_ids,
        parent=parent,
        r=r,
        x=x,
        p_load=rng.uniform(0, 0.2, n),
        q_load=rng.uniform(0, 0.1, n),
        base_kv=float(rng.uniform(0.4, 33.0)),
        base_mva=float(rng.choice([1.0, 10.0, 100.0])),
        name="random",
    )


def _injections(net: Network, seed: int, size: tuple[int, ...] = ()) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 0.1 * net.base_mva, (*size, net.n_nodes))


SETTINGS = settings(max_examples=60, deadline=None)


@SETTINGS
@given(radial_networks())
def test_path_matrix_properties(net: Network) -> None:
    b = net.path_matrix()
    n = net.n_nodes
    assert b.shape == (n - 1, n)
    assert np.all(b[:, 0] == 0)
    assert np.array_equal(np.diag(b[:, 1:]), np.ones(n - 1))
    # column j: exactly the lines on the parent chain of j
    for j in range(1, n):
        chain = []
        k = j
        while k != 0:
            chain.append(k - 1)
            k = int(net.parent[k])
        expected = np.zeros(n - 1)
        expected[chain] = 1
        assert np.array_equal(b[:, j], expected)
    # B restricted to non-root nodes is invertible (unit triangular after ordering)
    assert np.isclose(abs(np.linalg.det(b[:, 1:])), 1.0)


@SETTINGS
@given(radial_networks(), st.integers(0, 10**6), st.floats(0.9, 1.1))
def test_lindistflow_linearity_and_superposition(net: Network, seed: int, v0: float) -> None:
    p1, q1, p2, q2 = (_injections(net, seed + k) for k in range(4))
    a, c = 0.7, -1.3

    def dv(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return lindistflow(net, p, q, v0=v0) - v0

    np.testing.assert_allclose(
        dv(a * p1 + c * p2, a * q1 + c * q2),
        a * dv(p1, q1) + c * dv(p2, q2),
        atol=1e-12,
    )
    np.testing.assert_allclose(dv(p1, q1), dv(p1, 0 * q1) + dv(0 * p1, q1), atol=1e-12)
    np.testing.assert_allclose(lindistflow(net, 0 * p1, 0 * q1, v0=v0), v0, atol=0)
    # the root injection is ignored
    p1b = p1.copy()
    p1b[0] += 123.0
    np.testing.assert_allclose(dv(p1b, q1), dv(p1, q1), atol=1e-12)


@SETTINGS
@given(radial_networks(), st.integers(0, 10**6), st.floats(0.9, 1.1))
def test_lindistflow_equals_recursive_form(net: Network, seed: int, v0: float) -> None:
    p = _injections(net, seed)
    q = _injections(net, seed + 1)
    v = lindistflow(net, p, q, v0=v0)
    # line flow into j = total load (minus injection) of the subtree below j, p.u.
    p_pu, q_pu = p / net.base_mva, q / net.base_mva
    p_flow = -p_pu.copy()
    q_flow = -q_pu.copy()
    for j in net.depth_order[::-1][:-1]:  # children before parents, root excluded
        par = net.parent[j]
        if par != 0:
            p_flow[par] += p_flow[j]
            q_flow[par] += q_flow[j]
    v_rec = np.empty(net.n_nodes)
    v_rec[0] = v0
    for j in net.depth_order[1:]:
        v_rec[j] = v_rec[net.parent[j]] - (net.r[j] * p_flow[j] + net.x[j] * q_flow[j]) / v0
    np.testing.assert_allclose(v, v_rec, atol=1e-12)


@SETTINGS
@given(radial_networks(), st.integers(0, 10**6), st.floats(0.9, 1.1))
def test_sensitivity_matches_lindistflow_and_batch(net: Network, seed: int, v0: float) -> None:
    p = _injections(net, seed, (5,))
    q = _injections(net, seed + 1, (5,))
    v = lindistflow(net, p, q, v0=v0)
    assert v.shape == (5, net.n_nodes)
    m_r, m_x = net.voltage_sensitivity(v0)
    assert np.all(m_r[0] == 0)
    assert np.all(m_r[:, 0] == 0)
    np.testing.assert_allclose(m_r, m_r.T, atol=0)
    np.testing.assert_allclose(v, v0 + p @ m_r.T + q @ m_x.T, atol=1e-12)
    for s in range(5):
        np.testing.assert_allclose(v[s], lindistflow(net, p[s], q[s], v0=v0), atol=1e-14)
    # more load never raises a voltage (r, x >= 0, sensitivities >= 0)
    assert np.all(m_r >= 0)
    assert np.all(m_x >= 0)


@SETTINGS
@given(radial_networks(), st.integers(0, 10**6), st.floats(0.9, 1.1))
def test_sensitivity_columns_equal_the_dense_product(net: Network, seed: int, v0: float) -> None:
    """The level-by-level column form is the dense ``B^T R B / (v0 S)`` it replaces."""
    b = net.path_matrix()
    np.testing.assert_array_equal(net.path_matrix_sparse().toarray(), b)
    dense_r = (b.T * net.r[1:]) @ b / (v0 * net.base_mva)
    dense_x = (b.T * net.x[1:]) @ b / (v0 * net.base_mva)
    cols = np.random.default_rng(seed).integers(0, net.n_nodes, size=7)
    m_r, m_x = net.voltage_sensitivity_to(cols, v0)
    np.testing.assert_allclose(m_r, dense_r[:, cols], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m_x, dense_x[:, cols], rtol=1e-12, atol=1e-15)
