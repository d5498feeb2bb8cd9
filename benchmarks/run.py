"""Run the table of benchmarks (``make bench``): every script of :data:`_harness.BENCHMARKS`.

``python benchmarks/run.py [--quick] [NAME ...] [-- ARGS]`` runs the named benchmarks (by
default every one marked for ``make bench``: stage 2, evaluation, stage 1, DR engine, AC,
sweep and the peak memory of ``wdrmpc reproduce``), each as a subprocess with its full
or (``--quick``) quick arguments, ``ARGS`` appended when one is named. Each prints its
table; its output is kept in ``results/bench/NAME.txt``. A failing benchmark (non-zero
exit status) fails the run (exit 1) after the others have run. ``--list`` prints the table
of benchmarks, those outside ``make bench`` included.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import BENCHMARKS, HERE, Benchmark, results_dir  # noqa: E402


def command(bench: Benchmark, *, quick: bool, tmp: str, extra: Sequence[str] = ()) -> list[str]:
    """The command line of one benchmark (``{bin}``: the interpreter's folder, ``{tmp}``: a
    scratch folder)."""
    args = bench.quick if quick else bench.full
    fill = {"bin": str(Path(sys.executable).parent), "tmp": tmp}
    return [sys.executable, str(HERE / bench.script), *(a.format(**fill) for a in args),
            *extra]


def run(benches: Sequence[Benchmark], out: Path, *, quick: bool,
        extra: Sequence[str] = ()) -> list[str]:
    """Run each benchmark, print and keep its output; one line per failure."""
    failures = []
    for bench in benches:
        with tempfile.TemporaryDirectory(prefix=f"bench_{bench.name}_") as tmp:
            cmd = command(bench, quick=quick, tmp=tmp, extra=extra)
            print(f"\n## {bench.name}: {' '.join(cmd[1:])}", flush=True)
            # check=False: a failing script is reported (its output kept) and fails the run
            # at the end, after the remaining benchmarks
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        text = proc.stdout if proc.returncode == 0 else proc.stdout + proc.stderr
        (out / f"{bench.name}.txt").write_text(text)
        print(text, flush=True)
        if proc.returncode != 0:
            failures.append(f"{bench.name} ({' '.join(cmd[1:])}) exited with {proc.returncode}")
    return failures


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line and run the selected benchmarks."""
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    known = {b.name: b for b in BENCHMARKS}
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", metavar="NAME", help=f"any of {', '.join(known)}")
    ap.add_argument("--quick", action="store_true", help="each benchmark's quick arguments")
    ap.add_argument("--list", action="store_true", help="print the table of benchmarks")
    ap.add_argument("--out", default=None, help="results folder (default results/bench)")
    args = ap.parse_args(argv)
    if args.list:
        for b in BENCHMARKS:
            print(f"{b.name:<12} {b.script:<22} {'make bench' if b.in_make_bench else '':<11}"
                  f"{b.what}")
        return
    unknown = [n for n in args.names if n not in known]
    if unknown:
        ap.error(f"unknown benchmark {', '.join(unknown)}: one of {', '.join(known)}")
    if extra and len(args.names) != 1:
        ap.error("arguments after -- need exactly one benchmark name")
    benches = ([known[n] for n in args.names] if args.names
               else [b for b in BENCHMARKS if b.in_make_bench])
    failures = run(benches, results_dir(args.out), quick=args.quick, extra=extra)
    if failures:
        print("\nFAILED:\n" + "\n".join(f"* {f}" for f in failures), file=sys.stderr, flush=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
