"""The grid model's readings that do not come from the LP: names, voltage nodes, the
resistance of each node's path (the voltage figure's axis)."""

from __future__ import annotations

import numpy as np

from wdrmpc.mpc import TreeGrid
from wdrmpc.network import Network


def test_path_resistance_follows_the_tree_not_the_node_numbering() -> None:
    # 0 - 2 - 1 - 3: node 1 hangs from node 2, which comes after it in the arrays
    net = Network.from_arrays([10, 11, 12, 13], [-1, 2, 0, 1], [0.0, 0.02, 0.01, 0.04],
                              [0.0, 0.01, 0.01, 0.01], [0, 0.1, 0.1, 0.1], [0, 0, 0, 0],
                              base_kv=12.66, base_mva=10.0)
    grid = TreeGrid.from_network(net)
    r = np.asarray(net.r_ohm)
    want = np.array([0.0, r[2] + r[1], r[2], r[2] + r[1] + r[3]])
    np.testing.assert_allclose(grid.path_resistance_ohm(), want, rtol=1e-12)
    np.testing.assert_array_equal(grid.node_names, [10, 11, 12, 13])
    np.testing.assert_array_equal(grid.voltage_nodes, [0, 1, 2, 3])
    assert grid.bus_label(3) == 13
    assert grid.element(3) == "bus"
