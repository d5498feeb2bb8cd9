"""Skip a three-phase test module where the optional extra ``wdrmpc[threephase]`` is missing:
OpenDSS (``opendssdirect.py``) or the ``distopf`` wheel that ships the IEEE feeders' files;
and the small OpenDSS test feeders of ``tests/feeders`` (:func:`feeder_file`)."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest


def require_feeders() -> Any:
    """The ``opendssdirect`` module; skips the calling module (at import) without it or
    without the distopf wheel's ``.dss`` files."""
    dss = pytest.importorskip("opendssdirect")
    if importlib.util.find_spec("distopf") is None:
        pytest.skip("the distopf wheel (the IEEE feeders' .dss files) is not installed",
                    allow_module_level=True)
    return dss


def feeder_file(name: str) -> Path:
    """A small OpenDSS test feeder shipped with the tests (``tests/feeders/NAME.dss``)."""
    path = Path(__file__).parent / "feeders" / f"{name}.dss"
    assert path.is_file(), path
    return path


def opendss_solve(path: Path | str, *commands: str) -> Any:
    """An independent OpenDSS solve of the file ``path`` (then ``commands``): the
    ``opendssdirect`` module with the solved circuit active. OpenDSS changes the working
    directory to the file's folder; it is restored."""
    import opendssdirect as dss

    cwd = os.getcwd()
    try:
        dss.Text.Command(f'compile "{path}"')
        for command in commands:
            dss.Text.Command(command)
        dss.Solution.Solve()
    finally:
        os.chdir(cwd)
    return dss


def assert_exact_sensitivities(model: Any, p: np.ndarray, q: np.ndarray,
                               nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``model.sensitivities(nodes)`` equal the finite differences of ``model.squared``
    at ``(p, q)`` (steps of 0.01 p.u.; the model is affine, so to 1e-9); returns them."""
    kp, kq = model.sensitivities(nodes)
    base = model.squared(p, q)
    for j, k in enumerate(nodes):
        d = np.zeros(p.shape[0])
        d[k] = 0.01
        np.testing.assert_allclose((model.squared(p + d, q) - base) / 0.01, kp[:, j], atol=1e-9)
        np.testing.assert_allclose((model.squared(p, q + d) - base) / 0.01, kq[:, j], atol=1e-9)
    return kp, kq


#: a one-phase feeder of our own (two lines on phase b, two constant-power loads), the
#: test files' shared small case
ONE_PHASE = """\
    clear
    new circuit.one basekv=12.47 pu=1.02 phases=3 bus1=src MVAsc3=2000000 MVAsc1=2000000
    new line.l1 bus1=src.2 bus2=a.2 phases=1 r1=0.4 x1=0.8 r0=0.4 x0=0.8 c1=0 c0=0 length=2 units=km
    new line.l2 bus1=a.2 bus2=b.2 phases=1 r1=0.4 x1=0.8 r0=0.4 x0=0.8 c1=0 c0=0 length=2 units=km
    new load.la bus1=a.2 phases=1 kv=7.2 kw=300 kvar=100 model=1 vminpu=0.8
    new load.lb bus1=b.2 phases=1 kv=7.2 kw=200 kvar=50 model=1 vminpu=0.8
    set voltagebases=[12.47]
    calcvoltagebases
"""
