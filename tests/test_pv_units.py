"""``data.pv_units = "simbench"``: every SimBench PV site as a PV unit, without [[pv]] tables."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from wdrmpc.config import config_from_dict, load_config
from wdrmpc.errors import ConfigError

MV = "simbench:1-MV-rural--0-sw"
BASE = {
    "case": MV,
    "generators": [{"bus": 44}],
    "data": {"profile_source": "simbench", "profile_date": "2016-06-18",
             "pv_units": "simbench", "pv_months": [5, 6, 7, 8]},
}


def _cfg(**changes: object) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key].update(value)  # type: ignore[union-attr]
        else:
            out[key] = value
    return out


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"case": "case38si"}, "data.pv_units = 'simbench' needs a SimBench grid"),
        ({"data": {"profile_source": "builtin"}}, "set data.profile_source = 'simbench'"),
        ({"pv": [{"bus": 28}]}, "remove the 1 [[pv]] table(s) or set data.pv_units = 'listed'"),
        ({"data": {"pv_units": "all"}}, "data.pv_units = 'all' is not one of 'listed', "
                                        "'simbench'"),
    ],
)
def test_pv_units_errors_name_the_key_and_the_fix(changes: dict, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict(_cfg(**changes))
    assert needle in str(err.value)


def test_pv_units_default_is_listed() -> None:
    assert load_config("paper-38bus").data.pv_units == "listed"


pytest.importorskip("pandapower")
pytest.importorskip("simbench")


@pytest.fixture(scope="module")
def expanded() -> object:
    from wdrmpc.data import expand_pv_units

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return expand_pv_units(config_from_dict(BASE))


def test_expansion_is_one_unit_per_pv_site(expanded: object) -> None:
    from wdrmpc.data import expand_pv_units
    from wdrmpc.network import bus_map
    from wdrmpc.network._pandapower import simbench_net

    net = simbench_net("1-MV-rural--0-sw")
    bm = bus_map(net)
    sg = net.sgen[net.sgen["in_service"].astype(bool)]
    pv = sg[sg["profile"].str.startswith(("PV", "lv_"))]
    want: dict[int, float] = {}
    for b, p, s in zip(pv["bus"], pv["p_mw"], pv["scaling"], strict=True):
        want[bm[int(b)]] = want.get(bm[int(b)], 0.0) + float(p) * float(s)
    cfg = expanded
    assert [u.bus for u in cfg.pv] == sorted(want)  # type: ignore[attr-defined]
    np.testing.assert_allclose([u.rating_mw for u in cfg.pv],  # type: ignore[attr-defined]
                               [want[b] for b in sorted(want)])
    assert cfg.data.pv_units == "listed"  # type: ignore[attr-defined]
    assert expand_pv_units(cfg) is cfg  # a second expansion changes nothing


def test_expanded_data_equals_listed_data_and_shares_profiles(expanded: object) -> None:
    from wdrmpc.data import from_config

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lazy = from_config(config_from_dict(BASE), np.random.default_rng(0))  # expands too
        data = from_config(expanded, np.random.default_rng(0))
    np.testing.assert_array_equal(lazy.pv_errors_train, data.pv_errors_train)
    cfg = expanded
    r = len(cfg.pv)  # type: ignore[attr-defined]
    assert data.pv_errors_train.shape[2] == r == data.pv_profile_index.shape[0]
    # units sharing a profile have collinear errors: xi_u = rating_u e_p
    per_unit = data.pv_errors_train / data.pv_rating_mw
    idx = data.pv_profile_index
    assert 1 < idx.max() + 1 < r
    for p in range(idx.max() + 1):
        cols = per_unit[..., idx == p]
        np.testing.assert_allclose(cols, cols[..., :1].repeat(cols.shape[-1], axis=-1),
                                   atol=1e-12)
    # distinct profiles differ
    firsts = [int(np.flatnonzero(idx == p)[0]) for p in range(idx.max() + 1)]
    for a in firsts:
        for b in firsts:
            assert a == b or not np.allclose(per_unit[..., a], per_unit[..., b])


def test_builtin_pv_is_one_profile() -> None:
    from wdrmpc.data import from_config

    data = from_config(load_config("paper-38bus"), np.random.default_rng(0))
    np.testing.assert_array_equal(data.pv_profile_index, np.zeros(5, dtype=int))


def test_mvlv_rural_builtin_takes_every_pv_site() -> None:
    """The built-in on the 5,477-node MV/LV grid: 571 PV units (569 LV + 2 MV), 7 profiles."""
    from wdrmpc.data import expand_pv_units
    from wdrmpc.data._simbench import _pv_mixtures, simbench_year

    cfg = load_config("simbench-mvlv-rural")
    assert cfg.pv == ()
    assert cfg.data.pv_units == "simbench"
    assert len(cfg.stations) >= 20
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = expand_pv_units(cfg)
        mixes, index = _pv_mixtures(simbench_year(cfg.case), [u.bus for u in full.pv])
    assert len(full.pv) == 571
    assert sum(u.rating_mw for u in full.pv) == pytest.approx(12.870906)
    assert len(mixes) == 7
    assert index.shape == (571,)
    assert dataclasses.replace(full, pv=()).data.pv_units == "listed"


def test_mvlv_urban_builtin_takes_every_pv_site() -> None:
    """The built-in on the 10,453-node urban MV/LV grid: 805 LV PV units, 8 profiles; the
    hydro unit and the 25 stations sit at nodes of the grid (17 MV buses, 8 LV busbars)."""
    from wdrmpc.data import expand_pv_units
    from wdrmpc.data._simbench import _pv_mixtures, dispatchable_units, simbench_year
    from wdrmpc.network._pandapower import bus_map, simbench_net

    cfg = load_config("simbench-mvlv-urban")
    assert cfg.pv == ()
    assert cfg.data.pv_units == "simbench"
    assert cfg.grid.substation_in_decision_rule
    assert len(cfg.stations) >= 20
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = expand_pv_units(cfg)
        mixes, index = _pv_mixtures(simbench_year(cfg.case), [u.bus for u in full.pv])
        units = dispatchable_units(cfg.case)
        net = simbench_net(cfg.case.removeprefix("simbench:"))
    assert len(full.pv) == 805
    assert sum(u.rating_mw for u in full.pv) == pytest.approx(10.66915)
    assert len(mixes) == 8
    assert index.shape == (805,)
    assert [(g.bus, g.p_max_mw) for g in cfg.generators] == [(b, p) for b, _, p in units]
    nodes = set(bus_map(net).values())
    kv = net.bus["vn_kv"]
    assert all(s.bus in nodes for s in cfg.stations)
    assert sorted(float(kv[s.bus]) for s in cfg.stations) == [0.4] * 8 + [10.0] * 17
