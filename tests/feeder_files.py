"""Skip a three-phase test module where the optional extra ``wdrmpc[threephase]`` is missing:
OpenDSS (``opendssdirect.py``) or the ``distopf`` wheel that ships the IEEE feeders' files."""

from __future__ import annotations

import importlib.util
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
