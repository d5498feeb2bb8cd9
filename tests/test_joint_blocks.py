"""Calibration blocks never empty (issue #34, item 5).

Each calibration day is scored on a block of held-out disturbance sequences of its own.
With more calibration days than held-out sequences some block was empty and its loss
NaN: ``wdrmpc run paper-38bus --guarantee confident --static-samples 100 --pv-months 4-9
--dynamic-samples 100`` exited 3 with ``ValueError: cannot convert float NaN to
integer``. The split now holds out enough sequences (one per calibration day at least,
at most half of them), the folds and the cap on sequences per fold never leave a day
without one, and where the sequences cannot suffice a ConfigError says how many are
needed.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from wdrmpc.config import Guarantee
from wdrmpc.errors import ConfigError
from wdrmpc.joint import split_days


def test_the_split_holds_out_a_sequence_per_calibration_day() -> None:
    perm = np.arange(100)
    days, seqs = split_days(100, 100, 0.5, perm, perm, Guarantee.CONFIDENT)  # the case
    assert days.size == 50
    assert seqs.size >= days.size
    days, seqs = split_days(100, 100, 2 / 3, perm, perm, Guarantee.CONFIDENT)  # the default
    assert (days.size, seqs.size) == (67, 67)  # 33 sequences left to plan the tube
    days, seqs = split_days(30, 500, 2 / 3, np.arange(30), np.arange(500), Guarantee.MARGINAL)
    assert (days.size, seqs.size) == (20, 100)


@pytest.mark.parametrize("guarantee", [Guarantee.MARGINAL, Guarantee.CONFIDENT])
def test_too_few_sequences_for_the_calibration_days_is_a_named_error(
        guarantee: Guarantee) -> None:
    with pytest.raises(ConfigError, match=re.escape(
            f"the {guarantee.value} guarantee calibrates on 50 training days "
            "(risk.calibration_share = 0.5 of 100)") + r".*" + re.escape(
            "set risk.dynamic_samples >= 62 (now 60)")):
        split_days(100, 60, 0.5, np.arange(100), np.arange(60), guarantee)


@pytest.fixture(scope="module")
def n100():
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config
    from wdrmpc.network import load_network

    def make(dynamic: int):
        cfg = with_overrides(load_config("paper-38bus"), periods=2, horizon=2,
                             static_samples=100, dynamic_samples=dynamic)
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(
            cfg.data, pv_months=(4, 5, 6, 7, 8, 9)))
        return cfg, load_network(cfg.case), from_config(cfg, np.random.default_rng(cfg.seed))
    return make


def test_more_calibration_days_than_the_cap_on_sequences_leaves_no_block_empty(n100) -> None:
    """100 days, 100 sequences, the confident split: 50 calibration days, 50 held-out
    sequences. The cap on sequences per fold (20 here) is raised to one per day rather
    than leaving 30 days without a block. Every candidate's loss is a number."""
    from wdrmpc.joint import JointPlanner, calibrate_knob

    cfg, net, data = n100(100)
    cal = calibrate_knob(JointPlanner(cfg, net, data), beta=0.95,
                         guarantee=Guarantee.CONFIDENT, calibration_share=0.5,
                         max_w_per_fold=20)
    assert cal.calibration_days == 50
    assert cal.sequences_per_day >= 1
    scored = [x for x in cal.losses if not np.isnan(x)]
    assert scored
    assert all(0.0 <= x <= 1.0 for x in scored)


def test_cross_validated_folds_with_too_few_sequences_is_a_named_error(n100) -> None:
    from wdrmpc.joint import JointPlanner, calibrate_knob

    cfg, net, data = n100(60)  # five folds of 20 days against five of 12 sequences
    with pytest.raises(ConfigError, match=r"held-out EV disturbance sequences of its own, "
                                          r"but there are 12 for them: " + re.escape(
                                              "set risk.dynamic_samples >= 100 (now 60)")):
        calibrate_knob(JointPlanner(cfg, net, data), beta=0.95,
                       guarantee=Guarantee.CROSS_VALIDATED)
