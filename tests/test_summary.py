"""The run summary's schema: the typed summary is the file, its version, old files, the
documentation of every key, and the readers that take summaries back from disk."""

from __future__ import annotations

import copy
import dataclasses
import json
import re
import textwrap
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

import pytest

from wdrmpc._io import json_default
from wdrmpc.errors import SummaryError
from wdrmpc.runner import RunResult, run
from wdrmpc.summary import (
    SCHEMA_VERSION,
    CostSection,
    RiskSection,
    RunSummary,
    read_summary,
)

DOC = Path(__file__).resolve().parents[1] / "docs" / "summary-schema.md"
SMALL = {"target": "individual", "epsilon": 0.001, "periods": 2, "horizon": 3, "tests": 50,
         "rounds": 1}


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunResult, Path]:
    out = tmp_path_factory.mktemp("run")
    return run("paper-38bus", out=out, ac_scenarios=20, **SMALL), out / "summary.json"


def _file(small: tuple[RunResult, Path]) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(small[1].read_text(encoding="utf-8"))
    return data


def test_the_file_is_the_typed_summary_and_reads_back(small) -> None:
    res, path = small
    data = _file(small)
    assert next(iter(data)) == "schema_version"
    assert data["schema_version"] == SCHEMA_VERSION == 2
    assert data == json.loads(json.dumps(res.summary.as_dict(), default=json_default))
    back = read_summary(path)
    assert back.as_dict() == data  # key for key, in the file's order
    assert list(back.as_dict()) == list(data)
    assert back.reliability.joint == data["reliability"]["joint"]
    assert back.method.value == data["method"] == "wdr-mpc"
    assert back.cost.total == pytest.approx(sum(back.cost.parts().values()))
    assert back.ac.n_scenarios == 20
    assert not back.ac.failed


def test_a_summary_written_before_the_version_field_reads_as_version_1(small) -> None:
    data = _file(small)
    old = {k: v for k, v in data.items() if k != "schema_version"}
    back = RunSummary.from_dict(old)
    assert back.schema_version == 1  # its keys keep version 1's meanings
    assert back.as_dict() == {**data, "schema_version": 1}


@pytest.mark.parametrize(("change", "match"), [
    (lambda d: d.update(schema_version=3), r"schema version 3, newer than this wdrmpc "
                                           r"reads \(2\): upgrade wdrmpc"),
    (lambda d: d.update(schema_version="1"), r"schema_version = '1' is not a version number"),
    (lambda d: d["reliability"].update(foo=1.0), r"summary.json.reliability: unknown key\(s\) "
                                                 r"\['foo'\]"),
    (lambda d: d["cost"].pop("total"), r"summary.json.cost: the key 'total' is missing"),
    (lambda d: d.update(seed="zero"), r"summary.json.seed must be of type int, got 'zero'"),
    (lambda d: d.update(method="best-mpc"), r"summary.json.method = 'best-mpc' is not one of"),
    (lambda d: d["periods"].update(soft={"t0": 1}), r"summary.json.periods.soft must be a list"),
])
def test_a_summary_of_another_layout_is_refused_naming_the_file(small, tmp_path, change,
                                                                 match) -> None:
    data = copy.deepcopy(_file(small))
    change(data)
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    with pytest.raises(SummaryError, match=match) as err:
        read_summary(path)
    assert str(path) in str(err.value)
    assert f"delete {path} first" in str(err.value)


def test_per_row_and_joint_risk_sections_keep_their_keys() -> None:
    per_row = {"target": "individual", "beta": 0.95, "epsilon": 0.001, "epsilon_used": 0.001,
               "allocation": {"method": "none: every row at 1 - beta"}}
    assert RiskSection.from_dict(per_row).as_dict() == per_row  # no joint keys, no nulls
    box = {"target": "joint", "guarantee": "marginal", "confidence": None, "beta": 0.95,
           "epsilon": "auto", "epsilon_used": 0.0, "level_used": 0.0, "box": True,
           "allocation": {"method": "robust"}, "estimate_joint": None, "calibration": None,
           "planning_s": 0.5}
    out = RiskSection.from_dict(box).as_dict()
    assert out == box  # the joint run's nulls stay
    assert list(out) == list(box)
    assert "warning" not in out  # absent when unset
    assert "bonferroni_cost" not in out
    # a joint target the joint planner did not plan (nothing to calibrate): no joint keys
    unplanned = {**per_row, "target": "joint"}
    assert RiskSection.from_dict(unplanned).as_dict() == unplanned


def test_a_key_another_stage_adds_without_a_field_is_refused() -> None:
    parts = {"generation": 1.0, "substation": 2.0, "charging": 0.0, "degradation": 0.5,
             "total": 3.5}
    assert CostSection.from_dict(parts).as_dict() == parts
    with pytest.raises(SummaryError, match=r"unknown key\(s\) \['tax'\].*a field of "
                                           r"CostSection in wdrmpc/summary.py"):
        CostSection.from_dict({**parts, "tax": 1.0}, "summary.cost")


def _unwrapped(tp: Any) -> Any:
    """``X`` of ``IfSet[X]``, ``JointOnly[X]``, ``X | None``."""
    if get_origin(tp) is Annotated:
        tp = get_args(tp)[0]
    if get_origin(tp) in (Union, types.UnionType):
        inner = [a for a in get_args(tp) if a is not type(None)]
        tp = inner[0] if len(inner) == 1 else tp
    return tp


def _schema_keys(cls: type, prefix: str = "") -> set[str]:
    """Every key of the typed summary, dotted (``periods.soft[].t0``)."""
    from wdrmpc.summary import _hints

    keys = set()
    for f in dataclasses.fields(cls):
        name = f"{prefix}{f.name}"
        tp = _unwrapped(_hints(cls)[f.name])
        item = get_args(tp)[0] if get_origin(tp) is tuple else None
        value = get_args(tp)[1] if get_origin(tp) is Mapping else None
        listed = get_args(value)[0] if get_origin(value) is tuple else None
        if isinstance(item, type) and dataclasses.is_dataclass(item):
            keys |= _schema_keys(item, f"{name}[].")
        elif isinstance(value, type) and dataclasses.is_dataclass(value):  # {key: record}
            keys |= _schema_keys(value, f"{name}{{}}.")
        elif isinstance(listed, type) and dataclasses.is_dataclass(listed):  # {key: [record]}
            keys |= _schema_keys(listed, f"{name}{{}}[].")
        elif isinstance(tp, type) and dataclasses.is_dataclass(tp):  # a section or record
            keys |= _schema_keys(tp, f"{name}.")
        else:
            keys.add(name)
    return keys


def test_the_documented_keys_are_the_schema() -> None:
    text = DOC.read_text(encoding="utf-8")
    documented = re.findall(r"^\| `([^`]+)` \|", text, flags=re.MULTILINE)
    assert len(documented) == len(set(documented)), "a key documented twice"
    assert set(documented) == _schema_keys(RunSummary) | {"schema_version"}
    assert f"`schema_version` is the layout's version, **{SCHEMA_VERSION}**" in text


def test_a_sweep_resumes_a_summary_without_version(small, tmp_path) -> None:
    from wdrmpc.sweep import load_spec, run_sweep

    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(textwrap.dedent("""
        base = "paper-38bus"
        seeds = [0]
        [grid]
        epsilon = [0.001, 0.002]
        target = ["individual"]
        periods = [2]
    """), encoding="utf-8")
    done, missing = (p.point_id for p in load_spec(spec_path).points())
    data = _file(small)
    point = tmp_path / "out" / "points" / done
    point.mkdir(parents=True)
    (point / "summary.json").write_text(json.dumps(
        {**data, "schema_version": 3}), encoding="utf-8")
    with pytest.raises(SummaryError, match=rf"{re.escape(str(point))}.*delete "
                                           rf"{re.escape(str(point))} to compute"):
        run_sweep(spec_path, tmp_path / "out")
    assert not (tmp_path / "out" / "points" / missing).exists()  # refused before any work

    old = {k: v for k, v in data.items() if k != "schema_version"}
    (point / "summary.json").write_text(json.dumps(old), encoding="utf-8")
    (tmp_path / "out" / "points" / missing).mkdir()
    (tmp_path / "out" / "points" / missing / "summary.json").write_text(
        json.dumps(data), encoding="utf-8")
    result = run_sweep(spec_path, tmp_path / "out")
    assert result.computed == ()
    assert len(result.skipped) == 2
    # the old one read as version 1, the other as the version it was written in
    assert sorted(result.frame["schema_version"].tolist()) == [1, SCHEMA_VERSION]
    assert result.frame["cost.total"].tolist() == [data["cost"]["total"]] * 2


def test_an_experiment_reads_an_old_record_and_names_a_foreign_one(small, tmp_path) -> None:
    from wdrmpc.experiments import Experiment, run_experiment
    from wdrmpc.experiments._tables import joint_table

    exp = Experiment(name="tiny", config="paper-38bus", measure="run",
                     sweep={"epsilon": (0.001,)}, fixed=dict(SMALL))
    (point,) = exp.points()
    data = {k: v for k, v in _file(small).items() if k not in ("schema_version", "config")}
    folder = tmp_path / "points" / point.id
    folder.mkdir(parents=True)
    record = {"experiment": "tiny", "config": "paper-38bus", "measure": "run",
              "params": dict(point.params), "result": {"summary": data}, "elapsed_s": 1.0}
    (folder / "summary.json").write_text(json.dumps(record), encoding="utf-8")
    res = run_experiment(exp, tmp_path)
    assert res.computed == []
    recs = [{**r, "swept": {"variant": "wdr-individual"}} for r in res.records()]
    table = joint_table({"joint-38": recs})
    assert table["mean_cost"].tolist() == [data["cost"]["total"]]
    assert table["mean_epsilon"].tolist() == [data["risk"]["epsilon_used"]]

    record["result"]["summary"]["timing"]["wall_s"] = 1.0
    (folder / "summary.json").write_text(json.dumps(record), encoding="utf-8")
    with pytest.raises(SummaryError, match=rf"{re.escape(str(folder / 'summary.json'))} "
                                           r"\(result.summary\).timing: unknown key.*'wall_s'"
                                           rf".*delete {re.escape(str(folder))}"):
        run_experiment(exp, tmp_path)


def test_a_soft_report_reads_back_typed_and_a_foreign_key_is_named(small) -> None:
    from wdrmpc.simulation import SoftLimit, SoftReport, SoftWorst

    worst = SoftWorst(t0=1, element="phase a of bus", bus="rg60", step=0, slot=1,
                      clock="09:00", amount=0.004, unit="p.u.")
    report = SoftReport(periods=(1,), count=1,
                        families={"voltage lower": SoftLimit(count=3, applied=1, worst=worst)})
    res, _ = small
    summary = dataclasses.replace(res.summary, periods=dataclasses.replace(
        res.summary.periods, soft_summary=report))
    data = json.loads(json.dumps(summary.as_dict(), default=json_default))
    assert data["periods"]["soft_summary"]["families"]["voltage lower"]["worst"]["bus"] == "rg60"
    back = RunSummary.from_dict(data)
    assert back.periods.soft_summary == report  # the same typed record, key for key
    data["periods"]["soft_summary"]["families"]["voltage lower"]["worst"]["where"] = 1
    with pytest.raises(SummaryError, match=r"soft_summary.families.voltage lower.worst: "
                                           r"unknown key\(s\) \['where'\]"):
        RunSummary.from_dict(data)
