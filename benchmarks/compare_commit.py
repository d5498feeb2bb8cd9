"""Before/after in one run: stage 2 and the evaluation of an older commit vs this tree.

Run ``python benchmarks/compare_commit.py REV`` (for example ``bece221``, the commit
before the Devex pricing and the evaluation layout). It checks ``REV`` out into a
temporary git worktree, loads that commit's ``wdrmpc/mpc/_model.py`` and
``wdrmpc/evaluation/_reliability.py`` by file path beside the current ones, and times both
on the same inputs, alternating: ``fast_violations`` on 5000 realisations of the default
38-bus and 94-bus runs (best of 3), and ``Stage2Model`` over 12 periods of the projected
form (38-bus ``Tc = 16, N = 100``; 94-bus ``Tc = 8, N = 30``; median of the 11 warm
periods, twice). The old modules import the rest of ``wdrmpc`` from this tree, so ``REV``
must be recent enough for their imports to resolve (any commit since the ring-of-blocks
model works).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_stage2 import pieces  # noqa: E402


def _load(name: str, path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _evaluation(old: ModuleType) -> None:
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config
    from wdrmpc.evaluation import fast_violations
    from wdrmpc.network import load_network
    from wdrmpc.simulation import closed_loop

    for case in ("paper-38bus", "paper-94bus"):
        # the per-row target at the paper's radius (one closed loop, as the older commits)
        cfg = with_overrides(load_config(case), target="individual", epsilon=0.001)
        data = from_config(cfg, np.random.default_rng(cfg.seed))
        loop = closed_loop(cfg, load_network(cfg.case), data)
        rng = np.random.default_rng(0)
        w = data.disturbance_model.sample(rng, 5000)
        xi = data.sample_pv_errors_test(rng, 5000)
        best = {"old": np.inf, "new": np.inf}
        same = True
        for _ in range(3):
            for label, f in (("old", old.fast_violations), ("new", fast_violations)):
                t = time.perf_counter()
                out = f(loop, w, xi)
                best[label] = min(best[label], time.perf_counter() - t)
                if label == "old":
                    ref = out
                else:
                    same &= all(np.array_equal(out[k], ref[k]) for k in ref)
        print(f"evaluation {case}, 5000 realisations: old {best['old'] * 1e3:.1f} ms, new "
              f"{best['new'] * 1e3:.1f} ms, ratio {best['old'] / best['new']:.1f}, "
              f"identical results: {same}", flush=True)


def _stage2(old: ModuleType) -> None:
    from wdrmpc.mpc import Stage2Model

    for case, tc, n in (("paper-38bus", 16, 100), ("paper-94bus", 8, 30)):
        point = pieces(case, "projected", tc, n, 12)
        cfg, spec, dr = point.cfg, point.spec, point.dr
        for _ in range(2):
            for label, cls in (("old", old.Stage2Model), ("new", Stage2Model)):
                model = cls(spec, dr)
                soc = np.array([s.soc_init_mwh for s in cfg.stations])
                res = []
                for t0 in range(12):
                    r = model.solve(t0, soc)
                    res.append(r)
                    soc = r.applied["soc_next"]
                warm = res[1:]
                print(f"stage 2 {case} Tc={tc} N={n} {label}: update "
                      f"{np.median([r.update_s for r in warm]) * 1e3:.1f} ms, solve "
                      f"{np.median([r.solve_s for r in warm]) * 1e3:.1f} ms, total "
                      f"{np.median([r.online_s for r in warm]) * 1e3:.1f} ms, last objective "
                      f"{res[-1].objective:.9g}", flush=True)


def main() -> None:
    """Check out ``REV``, load its modules, time both versions."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the older commit to compare with")
    args = parser.parse_args()
    repo = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory(prefix="wdrmpc_rev_") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(tree),
                        args.rev], check=True, capture_output=True)
        try:
            src = tree / "src" / "wdrmpc"
            _evaluation(_load("old_reliability", src / "evaluation" / "_reliability.py"))
            _stage2(_load("old_model", src / "mpc" / "_model.py"))
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force",
                            str(tree)], check=False, capture_output=True)


if __name__ == "__main__":
    main()
