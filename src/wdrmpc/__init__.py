"""wdrmpc: Wasserstein distributionally robust MPC for distribution grids.

The public face of the package. Heavy submodules are imported lazily so that
``import wdrmpc`` and the command line start quickly.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from wdrmpc.errors import (
    ConfigError,
    DataError,
    InfeasibleError,
    NetworkError,
    OutputError,
    TubeError,
    WdrmpcError,
)

__version__ = "0.1.0"

# public name -> submodule that defines it
_LAZY = {
    "Network": "wdrmpc.network",
    "load_network": "wdrmpc.network",
    "lindistflow": "wdrmpc.network",
    "ac_power_flow": "wdrmpc.network",
    "ScenarioConfig": "wdrmpc.config",
    "load_config": "wdrmpc.config",
    "run": "wdrmpc.runner",
    "RunResult": "wdrmpc.runner",
    "RunSummary": "wdrmpc.summary",
}

__all__ = [
    "ConfigError",
    "DataError",
    "InfeasibleError",
    "NetworkError",
    "OutputError",
    "TubeError",
    "WdrmpcError",
    "__version__",
    *sorted(_LAZY),
]


#: subpackages and modules reachable as attributes (``wdrmpc.preflight.check(...)``)
# without an import of their own; imported on first use
_SUBMODULES = ("config", "data", "dro", "evaluation", "experiments", "mpc", "network",
               "plots", "preflight", "simulation", "summary", "sweep", "tube")


def __getattr__(name: str) -> Any:
    if name in _SUBMODULES:
        return import_module(f"wdrmpc.{name}")
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'wdrmpc' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_SUBMODULES))
