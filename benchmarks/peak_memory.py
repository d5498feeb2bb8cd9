"""Peak memory of a command and all its descendants (dask workers included).

Run ``python benchmarks/peak_memory.py [--interval 0.2] -- CMD ARGS...``. Every
``interval`` seconds it reads the resident set size of the command's process tree from
``/proc`` (Linux) and keeps the peak of the *sum* over the tree and of the largest single
process; at the end it prints both with the wall time and the command's exit status.
Sampling can miss a spike shorter than the interval; the kernel's own high-water mark
of the largest process that the command waited for (``RUSAGE_CHILDREN``) is printed
beside it as a check.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

_PAGE = os.sysconf("SC_PAGE_SIZE")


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
    total = biggest = 0
    stack = [root]
    while stack:
        pid = stack.pop()
        try:
            rss = int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * _PAGE
        except (OSError, ValueError, IndexError):
            rss = 0
        total += rss
        biggest = max(biggest, rss)
        stack.extend(kids.get(pid, ()))
    return total, biggest


def measure(cmd: list[str], interval: float = 0.2, *, quiet: bool = False) -> dict[str, float]:
    """Run ``cmd``; return wall seconds, exit code and the sampled peaks (MiB)."""
    t0 = time.perf_counter()
    out = subprocess.DEVNULL if quiet else None  # quiet: drop the command's output
    proc = subprocess.Popen(cmd, stdout=out, stderr=out)
    peak_sum = peak_max = 0
    while proc.poll() is None:
        total, biggest = _tree_rss(proc.pid)
        peak_sum, peak_max = max(peak_sum, total), max(peak_max, biggest)
        time.sleep(interval)
    kernel = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # KiB -> MiB
    return {"wall_s": time.perf_counter() - t0, "returncode": float(proc.returncode),
            "peak_tree_mb": peak_sum / 2**20, "peak_process_mb": peak_max / 2**20,
            "kernel_max_child_mb": kernel}


def main() -> None:
    """Parse the command line, measure, print one line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interval", type=float, default=0.2, help="sampling period (s)")
    parser.add_argument("cmd", nargs=argparse.REMAINDER, help="-- then the command")
    args = parser.parse_args()
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not cmd:
        parser.error("give the command after --")
    r = measure(cmd, args.interval)
    print(f"{' '.join(cmd)}: exit {int(r['returncode'])}, {r['wall_s']:.0f} s wall, peak RSS "
          f"of the process tree {r['peak_tree_mb']:.0f} MiB (sum over processes), largest "
          f"process {r['peak_process_mb']:.0f} MiB (kernel high-water mark of the largest "
          f"waited-for child: {r['kernel_max_child_mb']:.0f} MiB)")
    sys.exit(int(r["returncode"]))


if __name__ == "__main__":
    main()
