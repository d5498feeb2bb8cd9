"""The paper's Sec. V experiments as specs, and the numbers the paper reports."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from wdrmpc.experiments._spec import VARIANTS, Experiment

__all__ = ["CASES", "PAPER", "PAPER_EXPERIMENTS", "paper_experiments"]

#: Short case label -> built-in config.
CASES = {"38": "paper-38bus", "94": "paper-94bus"}

#: Numbers printed in the paper (Sec. V), keyed by table/figure.
PAPER: dict[str, Any] = {
    "table1": {
        "epsilon": (0.0, 0.001, 0.002, 0.005),
        "dynamic": (0.8241, 0.8092, 0.8058, 0.8025),
        "static": (11.20, 11.15, 9.92, 9.92),
    },
    "table2": {
        "N": (10, 30, 50, 100),
        "exact": (733.04, 5143.64, 13842.33, None),  # None: "50000+"
        "lipschitz": (135.96, 463.04, 896.63, 2660.64),
    },
    "table3": {
        "beta": (0.98, 0.95, 0.90),
        "reliability": (0.991, 0.991, 0.982),
        "cost": (478.8, 477.7, 476.3),
    },
    "table4": {
        "stations": ((2,), (2, 6), (2, 6, 10, 12), (2, 6, 10, 12, 19, 20)),
        "offline_s": (496.82, 1054.71, 2011.11, 3044.00),
        "online_s": (313.77, 314.37, 315.31, 315.89),
        "reliability": (0.9990, 0.9992, 0.9905, 0.9947),
    },
    "online_94_s": 1057.2,
}

STATION_SETS = PAPER["table4"]["stations"]
#: PV history months of the Table II points (April-September: room for N = 100 plus tests)
TABLE2_PV_MONTHS = (4, 5, 6, 7, 8, 9)


#: The cost/reliability curves: each method over its knob (full and quick values).
FRONTIER: tuple[tuple[str, str, tuple[Any, ...], tuple[Any, ...]], ...] = (
    ("wdr-individual", "epsilon", (0.0003, 0.001, 0.003, 0.01, 0.03), (0.001, 0.01)),
    ("wdr-joint-conformal", "beta", (0.8, 0.9, 0.95, 0.99), (0.9, 0.95)),
    ("saa-mpc", "static_samples", (10, 20, 30, 45, 60), (10, 30)),
)


def _skip_exact(full_max: int, quick_max: int) -> Any:
    def skip(params: Mapping[str, Any], quick: bool) -> bool:
        cap = quick_max if quick else full_max
        return bool(params.get("formulation") == "exact"
                    and int(params["static_samples"]) > cap)

    return skip


def paper_experiments() -> list[Experiment]:
    """Every experiment :func:`~wdrmpc.experiments.reproduce` runs, for both cases."""
    exps: list[Experiment] = []
    for case, config in CASES.items():
        exps.append(Experiment(
            name=f"table1-{case}", config=config, measure="tubes",
            sweep={"epsilon": PAPER["table1"]["epsilon"]},
            description="Tube radius of dynamic and static uncertainty vs epsilon",
        ))
        # 94-bus quick: the exact per-sample LP is large, so a shorter horizon and N = 5
        quick2 = ({"periods": 1, "tests": 500} if case == "38"
                  else {"periods": 1, "tests": 500, "horizon": 8})
        n_quick = (5, 10) if case == "38" else (5,)
        exps.append(Experiment(
            name=f"table2-{case}", config=config, measure="run",
            sweep={"static_samples": (10, 30, 50, 100),
                   "formulation": ("exact", "lipschitz", "projected")},
            # N = 100 training days need more than the default summer (92 days): every
            # Table II point uses April-September (183 days), so N = 100 leaves 83 for tests
            fixed={"horizon": 16, "periods": 3, "tests": 5000, "rounds": 1,
                   "pv_months": TABLE2_PV_MONTHS},
            quick=quick2,
            quick_sweep={"static_samples": n_quick,
                         "formulation": ("exact", "lipschitz", "projected")},
            # exact at N = 100 is the paper's "50000+ s" (ours: about 4 minutes for the 3
            # periods); on the 94-bus case the exact LP (rows ~ nodes x N) is capped at 30
            skip=_skip_exact(100 if case == "38" else 30, 10),
            description="Stage-2 time, cost and reliability vs N: exact, Lipschitz, projected",
        ))
        exps.append(Experiment(
            name=f"fig3-{case}", config=config, measure="run",
            sweep={"dynamic_samples": (10, 30, 50, 100, 200, 500)},
            fixed={"tests": 5000, "rounds": 50},
            quick={"tests": 500, "rounds": 1, "periods": 4},
            quick_sweep={"dynamic_samples": (10, 50, 500)},
            description="Out-of-sample reliability vs the dynamic sample size",
        ))
        exps.append(Experiment(
            name=f"fig4-{case}", config=config, measure="run",
            sweep={"method": ("static", "normal-mpc", "saa-mpc", "wdr-mpc")},
            fixed={"tests": 500, "rounds": 1},
            quick={"periods": 4},
            description="Static, Normal MPC, SAA-MPC, WDR-MPC out of sample (500 tests)",
        ))
        exps.append(Experiment(
            name=f"table3-{case}", config=config, measure="run",
            sweep={"beta": PAPER["table3"]["beta"]},
            fixed={"tests": 5000, "rounds": 10},
            quick={"tests": 500, "rounds": 1, "periods": 4},
            description="Reliability and cost vs the confidence level beta",
        ))
        exps.append(Experiment(
            name=f"table4-{case}", config=config, measure="run",
            sweep={"stations": STATION_SETS},
            fixed={"tests": 5000, "rounds": 10},
            quick={"tests": 500, "rounds": 1, "periods": 3},
            description="Offline/online time and reliability vs the number of stations",
        ))
        exps.append(Experiment(
            name=f"joint-{case}", config=config, measure="run",
            sweep={"seed": tuple(range(10)), "variant": tuple(VARIANTS)},
            fixed={"tests": 5000, "rounds": 1},
            quick={"tests": 500, "periods": 4},
            quick_sweep={"seed": (0, 1), "variant": tuple(VARIANTS)},
            description="Joint reliability and cost over 10 training draws",
        ))
        for variant, knob, values, quick_values in FRONTIER:
            exps.append(Experiment(
                name=f"frontier-{case}-{variant}", config=config, measure="run",
                sweep={"variant": (variant,), knob: values, "seed": (0, 1, 2)},
                fixed={"tests": 5000, "rounds": 1},
                quick={"tests": 500, "periods": 4},
                quick_sweep={"variant": (variant,), knob: quick_values, "seed": (0,)},
                description=f"Cost vs joint reliability of {variant} over {knob}",
            ))
        exps.append(Experiment(
            name=f"traj-{case}", config=config, measure="trajectory",
            fixed={"tests": 500, "rounds": 1}, quick={"periods": 6},
            description="One closed-loop run's trajectories (figures 5-7)",
        ))
        exps.append(Experiment(
            name=f"ac-{case}", config=config, measure="ac",
            fixed={"tests": 500, "rounds": 1, "ac_scenarios": 10000},
            quick={"periods": 4, "ac_scenarios": 2000},
            description="AC (power-grid-model) validation of the LinDistFlow voltages",
        ))
    return exps


#: The experiments of :func:`reproduce` (a list of specs to copy from).
PAPER_EXPERIMENTS: tuple[Experiment, ...] = tuple(paper_experiments())
