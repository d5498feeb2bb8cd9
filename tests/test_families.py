"""The family registry: one declaration per family, read by the summary, the evaluation,
the soft fallback and the docs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from wdrmpc import families
from wdrmpc.families import (
    CURTAILMENT,
    SUBSTATION,
    VOLTAGE,
    VOLTAGE_UNBALANCE,
    Family,
    Side,
    box_violation,
)
from wdrmpc.summary import ReliabilitySection

DOC = Path(__file__).resolve().parents[1] / "docs" / "summary-schema.md"


@dataclasses.dataclass
class _Grid:
    n_nodes: int = 6
    n_dg: int = 2
    n_curtailment: int = 0
    unit_nodes: np.ndarray = dataclasses.field(default_factory=lambda: np.array([1, 2]))
    station_nodes: np.ndarray = dataclasses.field(default_factory=lambda: np.array([3]))
    unbalance_nodes: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(0, dtype=np.int64))
    unbalance_scale: float = 1.0
    substation_p_min_mw: float = -np.inf
    substation_p_max_mw: float = np.inf


def test_every_family_is_a_rate_of_the_summary_and_a_documented_key() -> None:
    fields = {f.name for f in dataclasses.fields(ReliabilitySection)}
    not_rates = {"joint", "ci95", "max_violation", "n_tests", "n_rounds", "violated_per_slot",
                 "violated_per_element", "in_sample_joint", "n_test_days", "n_pairs",
                 "interval95", "interval_draws", "warning"}
    assert set(families.names()) == fields - not_rates  # no rate without a family
    assert len(set(families.names())) == len(families.REGISTRY)
    doc = DOC.read_text(encoding="utf-8")
    for name in families.names():
        assert f"`reliability.{name}`" in doc, name


def test_presence_and_the_joint_count_follow_the_grid() -> None:
    tree = _Grid()
    assert families.present_names(tree) == ("soc", "charging_power", "generator", "voltage",
                                            "substation")
    assert "substation" not in families.counted_names(tree)  # unlimited: reported only
    limited = _Grid(substation_p_max_mw=5.0, n_curtailment=2)
    assert CURTAILMENT in families.present(limited)
    assert SUBSTATION in families.counted(limited)
    three = _Grid(unbalance_nodes=np.array([4, 5]), unbalance_scale=4.0)
    assert VOLTAGE_UNBALANCE in families.counted(three)
    np.testing.assert_array_equal(VOLTAGE.nodes(three), [1, 2, 3])  # not the unbalance ones
    np.testing.assert_array_equal(VOLTAGE_UNBALANCE.nodes(three), [4, 5])
    assert VOLTAGE_UNBALANCE.scale(three) == 4.0
    with pytest.raises(TypeError, match="device family"):
        SUBSTATION.nodes(tree)
    np.testing.assert_array_equal(families.GENERATOR.unit_nodes(limited), [1, 2])
    np.testing.assert_array_equal(families.SOC.unit_nodes(tree), [3])
    with pytest.raises(TypeError, match="network family"):
        VOLTAGE.unit_nodes(tree)


def test_the_soft_fallback_vocabulary_is_the_registry_s() -> None:
    assert VOLTAGE.limit(Side.LOWER) == "voltage lower"
    assert families.by_name("soc").limit(Side.UPPER) == "SoC upper"
    assert CURTAILMENT.row_label(Side.UPPER).startswith("curtailment at least 0")
    with pytest.raises(KeyError, match="no constraint family .frequency.; the families are soc"):
        families.by_name("frequency")


def test_a_family_declares_a_device_quantity_or_readout_rows_not_both() -> None:
    base = dict(name="x", label="x", unit="MW", soft_name="x", reads_pv_days=False,
                row_labels=("a", "b"), element="bus")
    with pytest.raises(ValueError, match="exactly one of device or rows"):
        Family(**base)
    with pytest.raises(ValueError, match="exactly one of device or rows"):
        Family(**base, device=lambda s: (s.p0, 0.0, 1.0),
               rows=lambda g: np.arange(1, g.n_nodes))
    with pytest.raises(ValueError, match="a device family names its units"):
        Family(**base, device=lambda s: (s.p0, 0.0, 1.0))


@given(arrays(float, (3, 5), elements=st.floats(-10, 10)),
       arrays(float, (3, 1), elements=st.floats(-5, 0)),
       arrays(float, (3, 1), elements=st.floats(0, 5)))
def test_the_box_violation_is_the_distance_beyond_the_nearest_limit(x, lo, hi) -> None:
    got = box_violation(x, lo, hi)
    for j in range(x.shape[1]):
        want = max(0.0, *(max(lo[e, 0] - x[e, j], x[e, j] - hi[e, 0]) for e in range(3)))
        assert got[j] == pytest.approx(want, abs=0)
    assert (box_violation(np.clip(x, lo, hi), lo, hi) == 0).all()
