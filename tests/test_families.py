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
from wdrmpc.config import load_config
from wdrmpc.families import (
    CURTAILMENT,
    SUBSTATION,
    VOLTAGE,
    VOLTAGE_UNBALANCE,
    Family,
    Side,
    box_violation,
)
from wdrmpc.mpc import place_rows
from wdrmpc.summary import ReliabilitySection

DOC = Path(__file__).resolve().parents[1] / "docs" / "summary-schema.md"


@dataclasses.dataclass
class _Grid:
    n_nodes: int = 6
    n_dg: int = 2
    n_curtailment: int = 0
    unit_nodes: np.ndarray = dataclasses.field(default_factory=lambda: np.array([1, 2]))
    station_nodes: np.ndarray = dataclasses.field(default_factory=lambda: np.array([3]))
    readouts: tuple[families.Readout, ...] = ()
    substation_p_min_mw: float = -np.inf
    substation_p_max_mw: float = np.inf


class _Phases:
    """A row source of one three-phase bus (nodes 1, 2, 3 its phases a, b, c)."""

    n_base = 4

    def branches(self) -> None:
        return None

    def phase_buses(self) -> tuple[families.PhaseBus, ...]:
        return (families.PhaseBus(name="b", nodes=np.array([1, 2, 3])),)


def test_every_family_is_a_rate_of_the_summary_and_a_documented_key() -> None:
    fields = {f.name for f in dataclasses.fields(ReliabilitySection)}
    not_rates = {"joint", "ci95", "max_violation", "n_tests", "n_rounds", "violated_per_slot",
                 "violated_per_element", "in_sample_joint", "n_test_days", "n_pairs",
                 "interval95", "interval_draws", "warning",
                 "voltage_unbalance_lindist3flow"}  # the model's estimate beside the AC rate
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
    grid = load_config("ieee13").grid
    three = _Grid(n_nodes=7, readouts=place_rows(_Phases(), grid, 4))
    assert VOLTAGE_UNBALANCE in families.counted(three)
    assert VOLTAGE_UNBALANCE not in families.present(tree)
    np.testing.assert_array_equal(VOLTAGE.nodes(three), [1, 2, 3])  # not the unbalance rows
    np.testing.assert_array_equal(VOLTAGE_UNBALANCE.nodes(three), [4, 5, 6])
    half = 0.5 * (grid.v_max_pu - grid.v_min_pu)
    assert VOLTAGE_UNBALANCE.scale(three) == pytest.approx(half / grid.voltage_unbalance_max_pu,
                                                           rel=1e-12)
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
    with pytest.raises(ValueError, match="exactly one of device, rows"):
        Family(**base)
    with pytest.raises(ValueError, match="exactly one of device, rows"):
        Family(**base, device=lambda s: (s.p0, 0.0, 1.0),
               rows=lambda g: np.arange(1, g.n_nodes))
    with pytest.raises(ValueError, match="exactly one of device, rows"):
        Family(**base, rows=lambda g: np.arange(1, g.n_nodes),
               declare=lambda source, grid: None)
    with pytest.raises(ValueError, match="only a family that declares its rows judges"):
        Family(**base, rows=lambda g: np.arange(1, g.n_nodes),
               judge=lambda rows, x: x)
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


def test_declared_rows_are_placed_on_one_scale_and_read_back_in_their_unit() -> None:
    """A family's rows in its own unit: the LP's readings map each row's plan interval
    onto the plan's voltage band, and the values read back exactly; the unbalance rows
    read a phase's deviation from its bus's mean."""
    grid = load_config("ieee13").grid
    (ro,) = place_rows(_Phases(), grid, 4)
    rows = ro.rows
    assert ro.family == "voltage_unbalance"
    assert rows.words == ("phase a of bus", "phase b of bus", "phase c of bus")
    v = np.array([1.0, 1.02, 0.99, 0.97])  # the source, then phases a, b, c
    zero = np.zeros(4)
    x = rows.values(v, zero, zero)
    np.testing.assert_allclose(x, v[1:] - v[1:].mean(), atol=1e-15)
    r = ro.readings(v, zero, zero)
    np.testing.assert_allclose(ro.unit_values(r), x, atol=1e-14)
    lo_plan = rows.lo + rows.margin
    hi_plan = rows.hi - rows.margin
    np.testing.assert_allclose(ro.readings_of_values(lo_plan), grid.v_min_pu
                               + grid.voltage_margin_pu, atol=1e-14)
    np.testing.assert_allclose(ro.readings_of_values(hi_plan), grid.v_max_pu
                               - grid.voltage_margin_pu, atol=1e-14)
    # judged row by row: the limits themselves map onto [v_min, v_max]
    np.testing.assert_allclose(ro.readings_of_values(rows.hi), grid.v_max_pu, atol=1e-14)


def test_placing_refuses_rows_that_do_not_fit() -> None:
    grid = load_config("ieee13").grid
    (ro,) = place_rows(_Phases(), grid, 4)
    good = ro.rows
    fam = dataclasses.replace(VOLTAGE_UNBALANCE, name="y")
    import wdrmpc.mpc._family_rows as fr

    with pytest.raises(ValueError, match="judged row by row, so its margin"):
        fr._check(fam, dataclasses.replace(good, margin=np.zeros(3)), 4, grid)
    with pytest.raises(ValueError, match="keeps no room"):
        fr._check(fam, dataclasses.replace(good, margin=np.full(3, 1.0)), 4, grid)
    with pytest.raises(ValueError, match=r"v_sens is \(3, 4\), not \(3, 5\)"):
        fr._check(fam, good, 5, grid)


def test_a_declaring_family_s_derived_hooks_are_not_given_twice() -> None:
    """No field of a family silently replaces another: a declaring family's scale,
    presence and measure come from its rows, and giving them too is refused;
    dataclasses.replace derives them afresh."""
    base = dict(name="x", label="x", unit="MW", soft_name="x", reads_pv_days=False,
                row_labels=("a", "b"), element="bus", declare=lambda source, grid: None)
    for extra in ({"scale": lambda g: 2.0}, {"present": lambda g: True},
                  {"measure": lambda ro, v: v}):
        with pytest.raises(ValueError, match="has its .* from them"):
            Family(**base, **extra)
    with pytest.raises(ValueError, match="gives a judge, not a measure"):
        Family(name="y", label="y", unit="p.u.", soft_name="y", reads_pv_days=False,
               row_labels=("a", "b"), element="bus", rows=lambda g: np.arange(1, 2),
               measure=lambda ro, v: v)
    again = dataclasses.replace(families.THERMAL, name="thermal2")
    assert again.measure is not None
    assert again.measure is not families.THERMAL.measure
    assert not again.present(_Grid())  # its own rows, not thermal's: none here
