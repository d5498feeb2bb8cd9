"""Before/after in one run: stage 2 and the evaluation of an older commit vs this tree.

Run ``python benchmarks/compare_commit.py REV`` (any git revision; ``bece221`` is the
commit before the Devex pricing and the evaluation layout). It unpacks ``REV``'s sources
(:class:`_harness.Revision`), loads its ``wdrmpc/mpc/_model.py`` and
``wdrmpc/evaluation/_reliability.py`` by file path beside the current ones, and times both
on the same inputs, alternating: ``fast_violations`` on 5000 realisations of the 38-bus
and 94-bus runs (named cases, per-row target at the paper's radius; best of 3), and
``Stage2Model`` over 12 periods of the projected form (38-bus ``Tc = 16, N = 100``;
94-bus ``Tc = 8, N = 30``; median of the 11 warm periods, twice). The old modules import
the rest of ``wdrmpc`` from this tree, so ``REV`` must be recent enough for their imports
to resolve (any commit since the ring-of-blocks model works).
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path
from types import ModuleType

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import Revision, alternate, planned_loop  # noqa: E402
from bench_stage2 import pieces  # noqa: E402


def _evaluation(old: ModuleType) -> None:
    from wdrmpc.evaluation import fast_violations

    for case in ("paper-38bus", "paper-94bus"):
        d = planned_loop(case)
        loop, data = d["loop"], d["data"]
        rng = np.random.default_rng(0)
        w = data.disturbance_model.sample(rng, 5000)
        xi = data.sample_pv_errors_test(rng, 5000)
        t_old, t_new = alternate([partial(old.fast_violations, loop, w, xi),
                                  partial(fast_violations, loop, w, xi)], 3)
        ref, out = old.fast_violations(loop, w, xi), fast_violations(loop, w, xi)
        same = all(np.array_equal(out[k], ref[k]) for k in ref)
        print(f"evaluation {case}, 5000 realisations: old {t_old * 1e3:.1f} ms, new "
              f"{t_new * 1e3:.1f} ms, ratio {t_old / t_new:.1f}, "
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
    """Unpack ``REV``, load its modules, time both versions."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the git revision to compare with")
    args = parser.parse_args()
    with Revision(args.rev) as rev:
        _evaluation(rev.fast_path())
        _stage2(rev.module("mpc/_model.py"))


if __name__ == "__main__":
    main()
