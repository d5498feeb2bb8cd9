"""What every benchmark shares: timers, memory probes, another revision's code, the results
folder, the named cases and the table of benchmarks that ``benchmarks/run.py`` runs.

* **Timers**: :func:`best_of`, :func:`median_of` (``repeat`` calls, the fastest or the
  median wall time, and the last result) and :func:`alternate` (several calls taking
  turns, so that a burst of load from other jobs hits all of them).
* **Memory**: :func:`peak_rss_mb` (the process's kernel high-water mark),
  :func:`reset_peak_rss` / :func:`current_rss_mb` (one phase's own peak),
  :func:`traced_peak_mb` (``tracemalloc``'s peak of one call: numpy reports to it) and
  :func:`measure_tree` (a command's wall time and the peak RSS of its whole process tree,
  sampled from ``/proc``).
* **Child processes**: :func:`emit` prints a measurement as one ``RESULT {json}`` line and
  :func:`run_child` runs a command and reads it back (or an error / timeout note), for
  points that need a fresh process (their own peak RSS, a time limit).
* **Revisions**: :class:`Revision` unpacks the ``src/`` of a git revision (``git
  archive``) into a temporary folder; :meth:`Revision.module` loads one of its modules by
  file path beside this tree's (its ``wdrmpc`` imports resolve to this tree), and
  :meth:`Revision.env` is an environment whose ``PYTHONPATH`` imports that revision's
  whole package in a child process. The revision is always an argument: no default.
* **Results**: :data:`RESULTS` (``results/bench/``, git-ignored, removed by ``make
  clean``) is the one output folder; :func:`write_results` writes ``NAME.json`` (with
  :func:`meta`: commit, date, CPUs, Python) and ``NAME.md``; :func:`markdown_table`
  formats rows.
* **Named cases**: :data:`CASES` maps a name to a built-in scenario and the benchmark's
  overrides (:func:`scenario`); :func:`planned_loop` runs its closed loop.
* **Benchmarks**: :data:`BENCHMARKS` is the table ``benchmarks/run.py`` (``make bench``)
  iterates: each script with its quick and full arguments.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import io
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
import tracemalloc
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
#: The one folder every benchmark writes to (``results/`` is git-ignored).
RESULTS = REPO / "results" / "bench"

T = TypeVar("T")


# ------------------------------------------------------------------------------ timers
def best_of(fn: Callable[[], T], repeat: int = 3) -> tuple[float, T]:
    """The fastest wall time (s) of ``repeat`` calls of ``fn``, and the last call's result."""
    times, out = _timed(fn, repeat)
    return min(times), out


def median_of(fn: Callable[[], T], repeat: int = 3) -> tuple[float, T]:
    """The median wall time (s) of ``repeat`` calls of ``fn``, and the last call's result."""
    times, out = _timed(fn, repeat)
    return float(statistics.median(times)), out


def _timed(fn: Callable[[], T], repeat: int) -> tuple[list[float], T]:
    if repeat < 1:
        raise ValueError(f"repeat must be at least 1, got {repeat}")
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return times, out


def alternate(fns: Sequence[Callable[[], object]], repeat: int = 3) -> list[float]:
    """The fastest wall time of each call, the calls taking turns ``repeat`` times."""
    best = [float("inf")] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            best[i] = min(best[i], best_of(fn, 1)[0])
    return best


# ------------------------------------------------------------------------------ memory
def peak_rss_mb() -> float:
    """The process's peak resident memory so far, MiB (the kernel's ``ru_maxrss``; since
    the last :func:`reset_peak_rss` where that worked)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS mark of this process (Linux >= 4.0: ``clear_refs`` 5),
    so that a later phase's own peak can be read; False where that is not possible."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def current_rss_mb() -> float:
    """The process's resident memory now, MiB (Linux ``/proc``; NaN elsewhere)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, ValueError, IndexError):
        return float("nan")
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def traced_peak_mb(fn: Callable[[], T]) -> tuple[float, T]:
    """Peak of Python and numpy allocations during ``fn()`` (``tracemalloc``), MiB, and its
    result. Tracing slows the call down: time it separately."""
    tracemalloc.start()
    try:
        out = fn()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return peak / 2**20, out


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # the command name may contain spaces and parentheses: split after the last ')'
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        kids.setdefault(ppid, []).append(int(entry.name))
    return kids


def _tree_rss(root: int) -> tuple[int, int]:
    """(sum, max) resident bytes over ``root`` and its descendants."""
    kids = _children()
    page = os.sysconf("SC_PAGE_SIZE")
    total = biggest = 0
    stack = [root]
    while stack:
        pid = stack.pop()
        try:
            rss = int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * page
        except (OSError, ValueError, IndexError):
            rss = 0
        total += rss
        biggest = max(biggest, rss)
        stack.extend(kids.get(pid, ()))
    return total, biggest


def measure_tree(cmd: Sequence[str], interval: float = 0.2, *, quiet: bool = False
                 ) -> dict[str, float]:
    """Run ``cmd``; its wall seconds, exit status and peak RSS (MiB) of its process tree.

    Every ``interval`` seconds it reads the resident set size of the command and all its
    descendants (dask workers included) from ``/proc`` and keeps the peak of the *sum*
    (``peak_tree_mb``) and of the largest single process (``peak_process_mb``). Sampling
    can miss a spike shorter than the interval; the kernel's high-water mark of the
    largest waited-for child (``kernel_max_child_mb``) is a check. ``quiet`` drops the
    command's output.
    """
    t0 = time.perf_counter()
    out = subprocess.DEVNULL if quiet else None
    proc = subprocess.Popen(list(cmd), stdout=out, stderr=out)
    peak_sum = peak_max = 0
    while proc.poll() is None:
        total, biggest = _tree_rss(proc.pid)
        peak_sum, peak_max = max(peak_sum, total), max(peak_max, biggest)
        time.sleep(interval)
    kernel = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {"wall_s": time.perf_counter() - t0, "returncode": float(proc.returncode),
            "peak_tree_mb": peak_sum / 2**20, "peak_process_mb": peak_max / 2**20,
            "kernel_max_child_mb": kernel}


# ------------------------------------------------------------------- child processes
_RESULT = "RESULT "


def emit(result: Mapping[str, Any]) -> None:
    """Print a child's measurement as the line :func:`run_child` reads back."""
    print(_RESULT + json.dumps(result), flush=True)


def run_child(cmd: Sequence[str], timeout: float | None = None,
              env: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Run ``cmd`` (a command whose last :func:`emit` line is its measurement).

    Returns ``{"status": "ok", "process_wall_s": ..., **measurement}``, or ``{"status":
    "timeout" | "error", "note": ...}`` (an error also keeps the end of ``stderr``).
    """
    env = {**os.environ, "PYTHONWARNINGS": "ignore", **(env or {})}
    t = time.perf_counter()
    try:
        proc = subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout,
                              env=env, check=False)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "note": f"over {timeout:.0f} s (killed)"}
    wall = time.perf_counter() - t
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(_RESULT)]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        return {"status": "error", "note": f"exit {proc.returncode}: {tail[0][:300]}",
                "stderr": proc.stderr[-4000:]}
    return {"status": "ok", "process_wall_s": wall, **json.loads(lines[-1][len(_RESULT):])}


# ------------------------------------------------------------------------- revisions
class Revision:
    """The ``src/`` folder of git revision ``rev``, unpacked into a temporary folder.

    Use as a context manager (the folder is removed on exit)::

        with Revision("HEAD~3") as old:
            rel = old.module("evaluation/_reliability.py")   # beside this tree's
            subprocess.run([...], env=old.env())              # its whole package
    """

    def __init__(self, rev: str) -> None:
        self.rev = rev
        self.commit = _git("rev-parse", "--short", f"{rev}^{{commit}}", what=f"revision {rev!r}")
        self.root: Path | None = None

    def __enter__(self) -> Revision:
        tar = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", self.commit,
                              "src"], capture_output=True, check=True).stdout
        self.root = Path(tempfile.mkdtemp(prefix=f"wdrmpc_{self.commit}_"))
        with tarfile.open(fileobj=io.BytesIO(tar)) as archive:
            if hasattr(tarfile, "data_filter"):  # Python >= 3.11.4
                archive.extractall(self.root, filter="data")
            else:
                archive.extractall(self.root)  # git's own archive of the repository
        return self

    def __exit__(self, *exc: object) -> None:
        if self.root is not None:
            shutil.rmtree(self.root, ignore_errors=True)
            self.root = None

    @property
    def src(self) -> Path:
        """The revision's ``src`` folder (holds its ``wdrmpc`` package)."""
        if self.root is None:
            raise RuntimeError("use Revision as a context manager: `with Revision(rev) as r:`")
        return self.root / "src"

    def module(self, path: str) -> ModuleType:
        """Load the revision's ``src/wdrmpc/PATH`` as a module of its own name
        (``wdrmpc_<commit>_<path>``), beside this tree's; its ``wdrmpc`` imports are this
        tree's, so the revision must be recent enough for them to resolve."""
        file = self.src / "wdrmpc" / path
        if not file.is_file():
            raise FileNotFoundError(f"revision {self.rev} ({self.commit}) has no "
                                    f"src/wdrmpc/{path}")
        name = f"wdrmpc_{self.commit}_" + path.removesuffix(".py").replace("/", "_")
        spec = importlib.util.spec_from_file_location(name, file)
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot load {file}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up
        spec.loader.exec_module(module)
        return module

    def fast_path(self) -> ModuleType:
        """The revision's module with ``fast_violations``: ``evaluation/_fast.py``, or
        ``evaluation/_reliability.py`` in revisions from before the fast path had a file
        of its own."""
        try:
            return self.module("evaluation/_fast.py")
        except FileNotFoundError:
            return self.module("evaluation/_reliability.py")

    def env(self) -> dict[str, str]:
        """An environment in which a child Python imports the revision's whole package."""
        path = os.pathsep.join(p for p in (str(self.src), os.environ.get("PYTHONPATH")) if p)
        return {**os.environ, "PYTHONPATH": path}


def _git(*args: str, what: str = "git") -> str:
    proc = subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                          check=False)
    if proc.returncode != 0:
        raise SystemExit(f"{what}: {proc.stderr.strip() or 'git failed'}")
    return proc.stdout.strip()


# --------------------------------------------------------------------------- results
def commit() -> str:
    """This checkout's commit, with the last commit that touched ``src/`` and whether it is
    modified (``'abc1234 (src/ at abc1234)'``)."""
    try:
        head = _git("rev-parse", "--short", "HEAD")
        src = _git("log", "-1", "--format=%h", "--", "src")
        dirty = _git("status", "--porcelain", "--", "src")
    except SystemExit:
        return "unknown"
    return f"{head} (src/ at {src}{', modified' if dirty else ''})"


def meta() -> dict[str, Any]:
    """Where and when a result was measured."""
    return {"commit": commit(), "date": time.strftime("%Y-%m-%d %H:%M"),
            "cpus": os.cpu_count(), "python": sys.version.split()[0],
            "load_average": os.getloadavg()[0]}


def results_dir(out: str | os.PathLike[str] | None = None) -> Path:
    """The results folder (``out``, default :data:`RESULTS`), created."""
    path = Path(out) if out is not None else RESULTS
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_results(name: str, data: Mapping[str, Any], lines: Sequence[str] = (),
                  out: str | os.PathLike[str] | None = None) -> Path:
    """Write ``NAME.json`` (``{"meta": meta(), **data}``) and, with ``lines``, ``NAME.md``
    into the results folder; the JSON's path."""
    folder = results_dir(out)
    path = folder / f"{name}.json"
    path.write_text(json.dumps({"meta": meta(), **data}, indent=1, default=_plain))
    if lines:
        (folder / f"{name}.md").write_text("\n".join(lines) + "\n")
    return path


def _plain(value: Any) -> Any:
    """JSON for numpy scalars and arrays."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON: {type(value).__name__}")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> list[str]:
    """A markdown table's lines."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines


# ----------------------------------------------------------------------- named cases
#: The per-row target at the paper's fixed radius: the paper's Table II problem, with no
#: radius calibration or joint risk allocation mixed into the times.
PER_ROW = {"target": "individual", "epsilon": 0.001}
#: From this sample count on, built-in PV data use the whole TMY year: the default months
#: (June-August, 92 days split into training and test days) hold fewer training days.
WHOLE_YEAR_FROM_N = 60


@dataclass(frozen=True)
class Case:
    """A named benchmark input: a built-in scenario and the overrides the benchmark uses."""

    name: str
    config: str
    overrides: Mapping[str, Any] = field(default_factory=lambda: dict(PER_ROW))
    note: str = ""


CASES: dict[str, Case] = {c.name: c for c in (
    Case("paper-38bus", "paper-38bus", note="case38si, the paper's 38-bus feeder"),
    Case("paper-94bus", "paper-94bus", note="case94pi, the paper's 94-bus feeder"),
    Case("simbench-mv-rural", "simbench-mv-rural", note="SimBench 1-MV-rural--0-sw, 95 nodes"),
    Case("simbench-mvlv-rural", "simbench-mvlv-rural",
         note="SimBench 1-MVLV-rural-all-0-sw, 5,477 nodes (the simbench extra)"),
    Case("ieee13", "ieee13", note="IEEE 13, three-phase, 41 phase nodes (the threephase extra)"),
    Case("ieee123", "ieee123",
         note="IEEE 123, three-phase, 274 phase nodes (the threephase extra)"),
)}


def case(name: str) -> Case:
    """The named case (a clear error naming the known ones)."""
    try:
        return CASES[name]
    except KeyError:
        raise SystemExit(f"unknown case {name!r}: one of {', '.join(CASES)}") from None


def scenario(name: str, **overrides: Any) -> Any:
    """The case's scenario config with its overrides and ``overrides`` applied; a sample
    count from :data:`WHOLE_YEAR_FROM_N` on takes the whole year's PV history."""
    from wdrmpc.config import load_config, with_overrides

    c = case(name)
    cfg = with_overrides(load_config(c.config), **{**c.overrides, **overrides})
    if cfg.data.profile_source == "builtin" and cfg.risk.static_samples >= WHOLE_YEAR_FROM_N:
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(
            cfg.data, pv_months=tuple(range(1, 13))))
    return cfg


def pv_history(cfg: Any) -> str:
    """The PV history a scenario's samples come from, for the tables."""
    months = tuple(cfg.data.pv_months)
    if months == tuple(range(1, 13)):
        return "whole year"
    return "months " + ",".join(str(m) for m in months)


def inputs(cfg: Any) -> tuple[Any, Any, Any]:
    """``(config, network, data)`` of a scenario config: its PV units expanded (SimBench
    sites), its network, and its data drawn at its own seed, as ``wdrmpc run`` has them."""
    from wdrmpc.data import expand_pv_units, from_config
    from wdrmpc.network import load_network

    cfg = expand_pv_units(cfg)
    return cfg, load_network(cfg.case), from_config(cfg, np.random.default_rng(cfg.seed))


def planned_loop(name: str, **overrides: Any) -> dict[str, Any]:
    """The case's closed loop: ``{"config", "network", "data", "loop", "plan_s"}``."""
    from wdrmpc.simulation import closed_loop

    t = time.perf_counter()
    cfg, network, data = inputs(scenario(name, **overrides))
    loop = closed_loop(cfg, network, data)
    return {"config": cfg, "network": network, "data": data, "loop": loop,
            "plan_s": time.perf_counter() - t}


# ------------------------------------------------------------------------ benchmarks
@dataclass(frozen=True)
class Benchmark:
    """One row of the table ``benchmarks/run.py`` runs: a script and its arguments."""

    name: str
    script: str
    full: tuple[str, ...] = ()
    quick: tuple[str, ...] = ()
    what: str = ""
    in_make_bench: bool = True


BENCHMARKS: tuple[Benchmark, ...] = (
    Benchmark("stage2", "bench_stage2.py", (), ("--quick",),
              "stage-2 time per period, plain cvxpy check"),
    Benchmark("evaluation", "bench_eval.py", ("--throughput", "250000"),
              ("--throughput", "50000"), "realisations per second of evaluate"),
    Benchmark("stage1", "bench_tube.py", ("--repeat", "3"), ("--repeat", "1"),
              "tube gain and WDR bounds"),
    Benchmark("dro", "bench_dro.py", ("--repeat", "3"), ("--repeat", "1"),
              "DR-CVaR routines"),
    Benchmark("ac", "bench_ac.py", ("--scenarios", "10000"), ("--scenarios", "2000"),
              "batch AC power flow"),
    Benchmark("sweep", "bench_sweep.py", (),
              ("--points", "4", "--periods", "3", "--tests", "500", "--repeat", "1"),
              "2-worker dask sweep against a serial loop"),
    Benchmark("memory", "peak_memory.py",
              ("--quiet", "--", "{bin}/wdrmpc", "reproduce", "--out", "{tmp}"),
              ("--quiet", "--", "{bin}/wdrmpc", "reproduce", "--quick", "--out", "{tmp}"),
              "peak RSS of the process tree of wdrmpc reproduce"),
    Benchmark("scaling", "bench_scaling.py", (),
              ("--quick", "--cvxpy-timeout", "0", "--plot", ""),
              "stage 2 against the network size, one process per point", False),
    Benchmark("mvlv", "bench_mvlv.py", (), (), "data and stage 1 of a whole MV/LV system",
              False),
    Benchmark("joint_online", "bench_joint_online.py", (), ("--repeat", "1"),
              "online time of the joint target's plan against the per-row one, MV/LV", False),
    Benchmark("ieee9500_online", "bench_joint_online.py",
              ("ieee9500", "--level", "0.0125", "--epsilon", "0.001", "--max-s", "1",
               "--max-gib", "6"),
              ("ieee9500", "--level", "0.0125", "--epsilon", "0.001", "--repeat", "1",
               "--max-s", "1", "--max-gib", "6"),
              "online time and peak memory of the 9,500-node feeder's joint plan", False),
    Benchmark("simbench", "bench_simbench.py", (), ("1-MV-rural--0-sw",),
              "SimBench MV grids against pandapower", False),
    Benchmark("threephase", "bench_threephase.py", (), ("--feeders", "ieee13", "--repeat", "1"),
              "three-phase feeders: load, LinDist3Flow, error against OpenDSS", False),
    Benchmark("thermal_phase", "bench_thermal_phase.py", ("ieee123", "--scale", "1", "0.9"),
              ("ieee123", "--scale", "0.9", "--periods", "2", "--tests", "100", "--ac", "0"),
              "thermal rows on three-phase feeders: off against on, AC-judged", False),
    Benchmark("operating", "bench_operating.py", (), ("--feeders", "ieee13", "--repeat", "1"),
              "LinDist3Flow at an operating point; regulators hour by hour (--day)", False),
    Benchmark("reliability", "bench_reliability.py", ("--seeds", "20", "--tests", "2000"),
              ("--seeds", "1", "--tests", "300", "--histories", "N30", "--cases",
               "paper-38bus", "--out", "results/bench/reliability-quick.json"),
              "the price of reliability: joint reliability and cost across draws", False),
    Benchmark("joint_candidates", "joint_candidates.py", ("ieee13",), ("ieee13", "--tests", "50"),
              "the joint plan at chosen candidates, by family and rule participant", False),
    Benchmark("backtest", "bench_backtest.py", (),
              ("--cases", "paper-38bus", "--windows", "30", "--betas", "0.95", "--end",
               "2025-03-15", "--out", "{tmp}"),
              "a year of operation: the rolling guarantee against its targets", False),
    Benchmark("compare", "compare_commit.py", (), (),
              "stage 2 and evaluation of another revision (REV argument)", False),
)
