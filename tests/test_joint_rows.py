"""``solver.joint_rows = "per-candidate"``: each candidate of the joint target's knob is
planned with the per-row projected rows at its level and radius, screened at them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wdrmpc.config import load_config
from wdrmpc.data import expand_pv_units, from_config
from wdrmpc.errors import ConfigError
from wdrmpc.joint import JointPlanner, per_row_allocation
from wdrmpc.mpc import PeriodStatus
from wdrmpc.network import load_network


def _planner(case: str, **solver: object) -> JointPlanner:
    cfg = expand_pv_units(load_config(case))
    cfg = dataclasses.replace(
        cfg, time=dataclasses.replace(cfg.time, periods=3, horizon=4),
        solver=dataclasses.replace(cfg.solver, joint_rows="per-candidate", **solver))
    net = load_network(cfg.case)
    return JointPlanner(cfg, net, from_config(cfg, np.random.default_rng(cfg.seed)))


@pytest.mark.parametrize("case", ["paper-38bus", "paper-38bus-highpv"])
@pytest.mark.parametrize(("level", "epsilon"), [(0.05, 0.002), (0.05 / 4, 0.005)])
def test_the_screened_candidate_lp_has_the_optimum_of_every_row(
        case: str, level: float, epsilon: float) -> None:
    """The rows a candidate's LP drops cannot bind at its level and radius: the plans
    with every voltage row have the same optimum, period by period."""
    screened, full = _planner(case), _planner(case, voltage_rows="all")
    runs = []
    for pl in (screened, full):
        alloc = per_row_allocation(pl, level, epsilon, pl.config.risk.beta)
        runs.append(pl.run(alloc, epsilon))
    a, b = runs
    assert a.spec.row_nodes.size < b.spec.row_nodes.size  # the screening dropped rows
    assert all(p.status is PeriodStatus.OPTIMAL for p in a.periods + b.periods)
    assert np.allclose([p.objective for p in a.periods], [p.objective for p in b.periods],
                       rtol=1e-7, atol=1e-6)


def test_a_more_conservative_candidate_keeps_more_rows_and_costs_more() -> None:
    pl = _planner("paper-38bus-highpv")
    beta = pl.config.risk.beta
    loose = pl.run(per_row_allocation(pl, 0.05, 0.001, beta), 0.001)
    tight = pl.run(per_row_allocation(pl, 0.05, 0.03, beta), 0.03)
    assert tight.spec.row_nodes.size >= loose.spec.row_nodes.size
    assert tight.periods[0].objective > loose.periods[0].objective


def test_the_box_keeps_the_shared_lp() -> None:
    """Level 0 (the support box) has no per-row form: it is planned on the shared LP,
    whose rows are every node the support can reach."""
    pl = _planner("paper-38bus")
    box = pl.run(per_row_allocation(pl, 0.0, 0.0, pl.config.risk.beta), 0.0)
    assert np.array_equal(box.spec.row_nodes, pl.rows)


def test_a_bad_joint_rows_value_is_named() -> None:
    cfg = load_config("paper-38bus")
    with pytest.raises(ConfigError, match="solver.joint_rows = 'fast' is not one of 'shared', "
                                          "'per-candidate'"):
        dataclasses.replace(cfg.solver, joint_rows="fast")
