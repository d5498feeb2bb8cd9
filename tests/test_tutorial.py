"""docs/tutorial.md runs as written and prints what it shows.

Every code block after a ``<!-- tutorial: ... -->`` marker is a step, taken in the page's
order in one empty folder:

* ``file NAME``: the block is written to NAME; ``append NAME``: added to its end;
* ``same-toml NAME``: the block, read as TOML, equals the file NAME as it now is;
* ``run, exit code N``: every ``$ `` line is a shell command (``bash -c`` in the folder,
  the venv's ``bin`` first on ``PATH``) that must exit with N; the lines under it, but
  ``...`` (a cut), must appear in its output (stdout and stderr) in that order, whitespace
  collapsed. Timing values and the progress bar's length are free.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorial.md"
STEP = re.compile(r"<!-- tutorial: (?P<what>[^>]*?) -->\s*\n```[^\n]*\n(?P<body>.*?)^```",
                  re.M | re.S)
# rows whose numbers change from run to run: compared with every number free
VOLATILE = ("offline (s)", "online per period", " periods ━", "(candidates) ━")


def _steps(text: str) -> list[tuple[str, str]]:
    return [(m["what"].strip(), m["body"]) for m in STEP.finditer(text)]


def _norm(line: str) -> str:
    return " ".join(line.split())


def _pattern(line: str) -> re.Pattern[str]:
    """A documented output line as a pattern of a whole (normalised) output line."""
    text = _norm(line)
    pat = re.escape(text)
    if any(v in text for v in VOLATILE):
        pat = re.sub(r"\d+(?:[.:]\d+)*", r"[\\d.:]+", pat)
        pat = re.sub("━+", "━+", pat)
    return re.compile(pat)


def _commands(body: str) -> list[tuple[str, list[str]]]:
    """``[(command, documented output lines)]`` of a run block."""
    out: list[tuple[str, list[str]]] = []
    for line in body.splitlines():
        if line.startswith("$ "):
            out.append((line[2:], []))
        elif out:
            out[-1][1].append(line)
        elif line.strip():
            raise AssertionError(f"output before the first command: {line!r}")
    return out


def _missing(shown: list[str], real: str) -> str | None:
    """The first documented line that is not in ``real`` (in order), or None."""
    lines = [_norm(x) for x in real.splitlines()]
    at = 0
    for doc in shown:
        if not doc.strip() or doc.strip() == "...":
            continue
        pat = _pattern(doc)
        while at < len(lines) and not pat.fullmatch(lines[at]):
            at += 1
        if at == len(lines):
            return doc
        at += 1
    return None


def test_the_markers_parse() -> None:
    """Fast: the page has the steps the slow test needs (a renamed marker fails here)."""
    steps = _steps(TUTORIAL.read_text())
    kinds = [what.split()[0].rstrip(",") for what, _ in steps]
    assert set(kinds) <= {"file", "append", "same-toml", "run"}, kinds
    runs = [body for what, body in steps if what.startswith("run")]
    commands = [c for body in runs for c, _ in _commands(body)]
    assert "wdrmpc check my-feeder.toml" in commands
    assert "wdrmpc check my-grid.toml" in commands
    # part 3: the built-in three-phase feeder, and an OpenDSS file alone and with devices
    assert "wdrmpc check ieee13" in commands
    assert "wdrmpc check dss:my-feeder3.dss" in commands
    assert "wdrmpc check my-feeder3.toml" in commands
    # the unbalance measure and the thermal ratings chosen in a scenario (grid.unbalance, ...)
    assert "wdrmpc check bare3.toml" in commands
    assert sum(c.startswith("wdrmpc run ") for c in commands) == 5
    for what, _ in steps:
        if what.startswith("run"):
            assert re.fullmatch(r"run, exit code \d+", what), what
    # the page's key claims are in the documented output, so the slow test checks them
    text = TUTORIAL.read_text()
    wide = "│ {:<43} │ {:>50} │".format  # the table as printed at 100 columns
    for claim in ("INFEASIBLE in 11 of 12 periods", "feasible in every period.",
                  wide("reliability target", "joint"),
                  wide("AC: voltage reliability (1000 realisations)", "0.0000"),
                  wide("AC: voltage reliability (1000 realisations)", "1.0000"),
                  wide("reliability joint, 95 % interval (Wilson)", "[0.9398, 1.0000]"),
                  # the default LVUR at 3 % holds my-feeder3; the phase measure at 2 % does not
                  wide("reliability voltage_unbalance", "1.0000"),
                  "LVUR within 3%: LinDist3Flow holds it in 1.0000 of the realisations",
                  "voltage unbalance upper: at phase c of bus 3, 07:00-23:00",
                  "thermal upper: at phase a of the branch to bus 1, 2",
                  "are not constant power in OpenDSS",
                  # the promise in the words the run prints, certified and not
                  wide("promise", " split conformal risk control (Angelopoulos et al."),
                  wide("promise", " no guarantee: no candidate passed the test on the"),
                  "The dominant cause is the voltage limits: it fails on 11.0% of the "
                  "calibration pairs"):
        assert claim in text, claim


@pytest.mark.slow
def test_tutorial_runs_as_written(tmp_path: Path) -> None:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["COLUMNS"] = "100"  # rich's table and bar as in an ordinary terminal
    env["NO_COLOR"] = "1"
    env.pop("FORCE_COLOR", None)
    env["PYTHONUNBUFFERED"] = "1"  # stdout and stderr interleaved as on a terminal
    steps = _steps(TUTORIAL.read_text())
    assert steps, "no <!-- tutorial: ... --> steps in docs/tutorial.md"
    ran = 0
    for what, body in steps:
        kind, _, arg = what.partition(" ")
        if kind == "file":
            (tmp_path / arg).write_text(body)
        elif kind == "append":
            path = tmp_path / arg
            path.write_text(path.read_text() + "\n" + body)
        elif kind == "same-toml":
            assert tomllib.loads(body) == tomllib.loads((tmp_path / arg).read_text()), (
                f"the full {arg} shown differs from the file the steps built")
        elif kind == "run,":
            code = int(arg.rsplit(" ", 1)[1])
            for command, shown in _commands(body):
                res = subprocess.run(["bash", "-c", command], cwd=tmp_path, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, timeout=120)
                real = res.stdout
                assert res.returncode == code, (
                    f"`{command}` exited with {res.returncode}, the tutorial says {code}:\n"
                    f"{real}")
                gone = _missing(shown, real)
                assert gone is None, (
                    f"`{command}`: the tutorial shows\n  {gone}\nwhich its output lacks "
                    f"(in this order):\n{real}")
                ran += 1
        else:
            raise AssertionError(f"unknown tutorial step {what!r}")
    assert ran >= 8
    assert (tmp_path / "results" / "my-feeder" / "summary.json").is_file()
    assert (tmp_path / "results" / "my-grid" / "summary.json").is_file()
    assert (tmp_path / "results" / "my-feeder3" / "summary.json").is_file()
