"""Peak memory of a command and all its descendants (dask workers included).

Run ``python benchmarks/peak_memory.py [--interval 0.2] [--quiet] -- CMD ARGS...``
(``make bench`` runs it on ``wdrmpc reproduce --quick``). Every ``interval`` seconds it
reads the resident set size of the command's process tree from ``/proc`` (Linux) and keeps
the peak of the *sum* over the tree and of the largest single process
(:func:`_harness.measure_tree`); at the end it prints both with the wall time and the
command's exit status, as a one-row table, writes ``results/bench/memory.json`` and exits
with the command's status. Sampling can miss a spike shorter than the interval; the
kernel's own high-water mark of the largest process that the command waited for
(``RUSAGE_CHILDREN``) is printed beside it as a check.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import markdown_table, measure_tree, write_results  # noqa: E402


def main() -> None:
    """Parse the command line, measure, print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interval", type=float, default=0.2, help="sampling period (s)")
    parser.add_argument("--quiet", action="store_true", help="drop the command's own output")
    parser.add_argument("--out", default=None, help="results folder (default results/bench)")
    parser.add_argument("cmd", nargs=argparse.REMAINDER, help="-- then the command")
    args = parser.parse_args()
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not cmd:
        parser.error("give the command after --")
    r = measure_tree(cmd, args.interval, quiet=args.quiet)
    label = " ".join([Path(cmd[0]).name, *cmd[1:]])
    lines = markdown_table(
        ["command", "exit", "wall s", "peak RSS of the process tree MiB (sum)",
         "largest process MiB", "kernel high-water mark, largest waited-for child MiB"],
        [[f"`{label}`", int(r["returncode"]), f"{r['wall_s']:.0f}", f"{r['peak_tree_mb']:.0f}",
          f"{r['peak_process_mb']:.0f}", f"{r['kernel_max_child_mb']:.0f}"]])
    write_results("memory", {"command": cmd, **r}, lines, args.out)
    print("\n".join(lines))
    sys.exit(int(r["returncode"]))


if __name__ == "__main__":
    main()
