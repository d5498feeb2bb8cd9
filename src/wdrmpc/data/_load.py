"""A scenario loaded once: the configuration with its PV units expanded, the network read
and the configuration checked against it, and the data built, handed as one value to the
pre-flight check, the run and the outputs (so a ``wdrmpc run`` reads its network once)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.data._scenario import ScenarioData, from_config
from wdrmpc.data._simbench import expand_pv_units
from wdrmpc.network import load_network

if TYPE_CHECKING:
    from wdrmpc.config import ScenarioConfig
    from wdrmpc.network import Network, PhaseNetwork

__all__ = ["Scenario", "load_scenario"]


@dataclass(frozen=True, eq=False)
class Scenario:
    """One scenario, loaded: :attr:`config` (PV units expanded, checked against the
    network), :attr:`network` and :attr:`data` (drawn from the seed's stream)."""

    config: ScenarioConfig
    network: Network | PhaseNetwork
    data: ScenarioData
    #: the seed's stream after the data were drawn: the evaluation goes on from here
    rng_state: Mapping[str, Any]

    def evaluation_rng(self) -> np.random.Generator:
        """A generator at :attr:`rng_state`: the out-of-sample tests draw from it (the
        same stream an uninterrupted draw of data and tests would use), anew each call."""
        rng = np.random.default_rng()
        rng.bit_generator.state = dict(self.rng_state)
        return rng


def load_scenario(config: ScenarioConfig, *,
                  before_data: Callable[[ScenarioConfig, int], None] | None = None
                  ) -> Scenario:
    """Expand the PV units (``data.pv_units = "simbench"``), read the network, check every
    device bus against it, call ``before_data(config, n_nodes)`` (the memory check: a
    named error before the arrays are allocated), and draw the data from ``config.seed``.

    Raises the network's, the configuration's and the data's named errors.
    """
    cfg = expand_pv_units(config)
    network = load_network(cfg.case)
    cfg.validate_against(network.bus_ids, int(network.bus_ids[0]), network.bus_names)
    if before_data is not None:
        before_data(cfg, int(network.n_nodes))
    rng = np.random.default_rng(cfg.seed)
    data = from_config(cfg, rng)
    return Scenario(config=cfg, network=network, data=data, rng_state=rng.bit_generator.state)
