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
