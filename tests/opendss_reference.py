"""OpenDSS of a feeder's own file with a scenario's devices added as constant-power
elements, built plainly from the config: the reference the three-phase tests hold the
package's voltages against (``tests/test_threephase_stage2.py``, the LP's plan;
``tests/test_threephase_ac.py``, the run's AC check by :class:`wdrmpc.network.DssFlow`).

Import it after ``pytest.importorskip("opendssdirect")``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import opendssdirect as dss

from wdrmpc.network import _opendss as odss

D = dss.dss if hasattr(dss, "dss") else dss
#: OpenDSS node suffix of each device phase
NODES = {"abc": ".1.2.3", "a": ".1", "b": ".2", "c": ".3"}

#: one added element: (kind ``"generator"`` or ``"load"``, name, bus, phase, kW, kvar)
Element = tuple[str, str, int, str, float, float]


def plain_solve(case: str, loadmult: float = 1.0) -> dict[str, float]:
    """OpenDSS's own solve of the file (controls acting), then, at ``loadmult``, a solve
    with the controls off: node name -> |V| p.u."""
    D.Text.Command(f'compile "{odss.feeder_path(case)}"')
    for c in odss.FEEDER_COMMANDS.get(case, ()):
        D.Text.Command(c)
    D.Solution.Solve()
    if loadmult != 1.0:
        D.Text.Command("set controlmode=off")
        D.Text.Command(f"set loadmult={loadmult:.12g}")
        D.Solution.Solve()
    assert D.Solution.Converged()
    return node_voltages()


def node_voltages() -> dict[str, float]:
    """Node name -> |V| p.u. of the last solve."""
    return dict(zip((n.lower() for n in D.Circuit.AllNodeNames()), D.Circuit.AllBusMagPu(),
                    strict=True))


def solve_with_elements(case: str, net: Any, loadmult: float,
                        elements: Iterable[Element]) -> np.ndarray:
    """|V| p.u. at ``net.dss_nodes``: the file solved with its controls acting, the
    controls then off (the regulators at that solve's taps), its loads at ``loadmult``
    and every element added as constant power (``model=1``, kept so from 0.5 to 1.5
    p.u.; an added load ``status=fixed``, which the multiplier does not scale), solved
    to 1e-9 p.u."""
    plain_solve(case)
    D.Text.Command("set controlmode=off")
    D.Text.Command("set tolerance=1e-9")
    D.Text.Command(f"set loadmult={loadmult:.12g}")
    kv = {b: float(k) for b, k in zip(net.buses, net.kv_base_ln, strict=True)}
    for kind, name, bus, phase, kw, kvar in elements:
        n = 3 if phase == "abc" else 1
        kv_el = kv[str(bus)] * (np.sqrt(3.0) if n == 3 else 1.0)
        D.Text.Command(f"new {kind}.{name} bus1={bus}{NODES[phase]} phases={n} kv={kv_el:.12g}"
                       f" kw={float(kw):.12g} kvar={float(kvar):.12g} model=1 vminpu=0.5"
                       " vmaxpu=1.5" + (" status=fixed" if kind == "load" else ""))
    D.Solution.Solve()
    assert D.Solution.Converged()
    ref = node_voltages()
    return np.array([ref[n] for n in net.dss_nodes])
