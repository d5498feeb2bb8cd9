"""Stage-1 timing: stations x dynamic samples x reformulation, T = Tl + Tc = 24.

Run: ``.venv/bin/python benchmarks/bench_tube.py [--repeat 3] [--n-jobs 1]``.
Times the gain design (once, cached afterwards) separately from the per-station
work (error propagation + WDR bounds) and the whole ``compute_stage1`` call (its own
timers, ``time_s``), best of ``--repeat``. Writes ``results/bench/stage1.json``.
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

import numpy as np

from wdrmpc.config import Method, Reformulation
from wdrmpc.tube import compute_stage1, design_gain

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import best_of, write_results  # noqa: E402


def _data(n: int, t: int, s: int, seed: int) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    h = np.arange(t)[:, None]
    d = 0.05 + 0.03 * np.sin(2 * np.pi * (h + 3 * np.arange(s)[None, :]) / 24.0)
    rng = np.random.default_rng(seed)
    w = -d * rng.uniform(-0.2, 0.2, size=(n, t, s))  # dt = 1 h: w = pred - actual
    return w, (-0.2 * d, 0.2 * d)


def main() -> None:
    """Print a table of stage-1 wall times."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    parser.add_argument("--n-jobs", type=int, default=1, help="worker processes")
    args = parser.parse_args()
    t = 24
    t_gain, k = best_of(lambda: design_gain(1.0), 1)
    print(
        f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}"
    )
    print(f"gain design (first call, incl. cvxpy import): {t_gain:.3f} s, K = {k:.12f}")
    print(f"T = {t}, beta = 0.95, eps = 0.001, method = wdr, n_jobs = {args.n_jobs}, "
          f"best of {args.repeat}")  # fmt: skip
    print(f"{'stations':>8} {'N':>6} {'reform.':>10} {'total_s':>10} {'per_station_s':>14}")
    rows = []
    for s in (1, 2, 4, 6):
        for n in (500, 5000):
            w, sup = _data(n, t, s, seed=s * 10 + n)
            for ref in (Reformulation.EXACT, Reformulation.LIPSCHITZ):
                best_total, best_per = np.inf, np.inf
                for _ in range(args.repeat):
                    res = compute_stage1(
                        w, sup, dt_h=1.0, beta=0.95, epsilon=0.001, method=Method.WDR_MPC,
                        reformulation=ref, soc_min=0.0, soc_max=0.3, p_ch_max=0.1,
                        p_dch_max=0.1, n_jobs=args.n_jobs,
                    )  # fmt: skip
                    best_total = min(best_total, res.time_s)
                    best_per = min(best_per, float(res.time_s_per_station.mean()))
                print(f"{s:>8} {n:>6} {ref.value:>10} {best_total:>10.4f} {best_per:>14.4f}",
                      flush=True)
                rows.append({"stations": s, "N": n, "reformulation": ref.value,
                             "total_s": best_total, "per_station_s": best_per})
    write_results("stage1", {"gain_s": t_gain, "gain": k, "repeat": args.repeat,
                             "n_jobs": args.n_jobs, "rows": rows})


if __name__ == "__main__":
    main()
