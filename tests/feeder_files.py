"""Skip a three-phase test module where the optional extra ``wdrmpc[threephase]`` is missing:
OpenDSS (``opendssdirect.py``) or the ``distopf`` wheel that ships the IEEE feeders' files;
and the small OpenDSS test feeders of ``tests/feeders`` (:func:`feeder_file`)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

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
