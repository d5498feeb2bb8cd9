"""The ``[risk]`` section: the reliability target, its guarantee and the samples."""

from __future__ import annotations

from dataclasses import dataclass

from wdrmpc.config._checks import _check, _finite, _int, _parse_choices
from wdrmpc.config._choices import Allocation, Guarantee, Target
from wdrmpc.errors import ConfigError

__all__ = ["RiskConfig"]


@dataclass(frozen=True, kw_only=True)
class RiskConfig:
    """Risk and sample settings.

    ``target = "joint"``: ``beta`` is the probability that the whole closed-loop run has no
    violation (docs/reliability.md); ``"individual"``: each uncertain row gets
    ``1 - beta`` (the paper's reading). ``epsilon = "auto"`` chooses the radius from the
    training days (joint target only).

    Under the joint target, ``allocation = "conformal"`` (default) keeps every row at
    ``1 - beta`` and calibrates one knob (the radius for ``"auto"``, else the per-row
    level) on the closed loop's outcome on held-out training days; ``guarantee`` says
    which promise: ``"marginal"`` (split conformal risk control: on average over the draw
    of the calibration and test days), ``"confident"`` (Learn then Test: for at least
    ``confidence`` of the draws), both planned on the fit days and calibrated on the
    others (``calibration_share`` of the training days calibrate), or
    ``"cross-validated"`` (a K-fold estimate over ``folds`` folds for the plan refitted
    on all days: no finite-sample guarantee). ``"iterative"`` and
    ``"bonferroni"`` split ``1 - beta`` over the rows (union bound); ``"robust"`` gives
    every row zero budget (the support box schedule).
    """

    beta: float = 0.95
    epsilon: float | str = 0.001
    epsilon_dynamic: float | None = None
    static_samples: int = 30
    dynamic_samples: int = 500
    tests: int = 5000
    rounds: int = 50
    target: Target = Target.JOINT
    allocation: Allocation = Allocation.CONFORMAL
    folds: int = 5
    guarantee: Guarantee = Guarantee.MARGINAL
    confidence: float = 0.9
    calibration_share: float = 2 / 3

    def __post_init__(self) -> None:
        _finite(self.beta, "risk.beta")
        _check(0 < self.beta < 1, f"risk.beta = {self.beta} must be in (0, 1)")
        _parse_choices(self, "risk", {"target": Target, "allocation": Allocation,
                                      "guarantee": Guarantee})
        _finite(self.confidence, "risk.confidence")
        _check(0 < self.confidence < 1,
               f"risk.confidence = {self.confidence} must be in (0, 1): the share of training "
               "draws on which a confident run holds beta (e.g. 0.9)")
        _finite(self.calibration_share, "risk.calibration_share")
        _check(0 < self.calibration_share < 1,
               f"risk.calibration_share = {self.calibration_share} must be in (0, 1): the "
               "share of the training days that calibrate the marginal or confident "
               "guarantee (the others plan), e.g. 0.5")
        _check(self.guarantee in (Guarantee.MARGINAL, Guarantee.CROSS_VALIDATED)
               or self.allocation in (
                   Allocation.CONFORMAL, Allocation.ROBUST),
               (f"risk.guarantee = 'confident' is certified by the conformal calibration (or "
                f"the robust box); risk.allocation = {self.allocation!r} makes no confident "
                "promise: set risk.allocation = 'conformal'")
               if self.guarantee is Guarantee.CONFIDENT else
               (f"risk.guarantee = 'rolling' moves the conformal knob online (or plans the "
                f"robust box); risk.allocation = {self.allocation!r} has no such knob: set "
                "risk.allocation = 'conformal'"))
        if isinstance(self.epsilon, str):
            _check(self.epsilon == "auto",
                   f"risk.epsilon = {self.epsilon!r} must be a number >= 0 (MW) or 'auto'")
            _check(self.target is Target.JOINT,
                   "risk.epsilon = 'auto' calibrates the radius for the joint target; set "
                   "risk.target = 'joint' (--target joint) or give a radius in MW "
                   "(--epsilon 0.001)")
        else:
            _finite(self.epsilon, "risk.epsilon")
            _check(self.epsilon >= 0, f"risk.epsilon = {self.epsilon} must be >= 0")
        if self.epsilon_dynamic is not None:
            _finite(self.epsilon_dynamic, "risk.epsilon_dynamic")
            _check(self.epsilon_dynamic >= 0, "risk.epsilon_dynamic must be >= 0")
        _int(self.static_samples, "risk.static_samples", 1)
        _int(self.dynamic_samples, "risk.dynamic_samples", 1)
        _int(self.tests, "risk.tests", 1)
        _int(self.rounds, "risk.rounds", 1)
        _int(self.folds, "risk.folds", 2)

    @property
    def auto_epsilon(self) -> bool:
        """Whether the radius is chosen from the data (``epsilon = "auto"``)."""
        return isinstance(self.epsilon, str)

    @property
    def radius(self) -> float:
        """The Wasserstein radius (MW) of the static set; ``"auto"`` must be resolved first."""
        if isinstance(self.epsilon, str):
            raise ConfigError("risk.epsilon = 'auto' is resolved by wdrmpc.run (calibration on "
                              "the training days); resolve it before building the problem")
        return float(self.epsilon)

    @property
    def epsilon_tube(self) -> float:
        """Radius used for the dynamic (tube) ambiguity set."""
        return self.radius if self.epsilon_dynamic is None else self.epsilon_dynamic
