"""What `identify` returns: each friction model's fit, and the chosen one with its context."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

import diffsim

from .bayes._log_posterior import FitProblem


@dataclasses.dataclass(frozen=True)
class ModelFit:
    """One friction model fitted to the trials."""

    friction: str
    names: tuple[str, ...]  # free physical parameters
    values: dict[str, float]  # every physical parameter the model uses (free and fixed)
    std: dict[str, float]  # from covariance_robust
    covariance: np.ndarray  # [free, free], physical units: Gauss-Newton sigma^2 (J^T J)^-1
    correlation: np.ndarray  # of covariance_robust
    fixed: dict[str, float]
    start: dict[str, float]  # the values the fit started from (equation error, user's guesses)
    trials: list[dict]
    criteria: dict[str, float]
    warnings: list[str]
    optimiser: dict[str, Any]
    # The optimum and its layout, where `identify.sample_posterior` starts its chain.
    problem: FitProblem | None = dataclasses.field(default=None, repr=False, compare=False)
    # Robust to autocorrelated residuals (`_covariance.robust`); what std and ci95 use.
    covariance_robust: np.ndarray | None = None
    uncertainty: dict = dataclasses.field(default_factory=dict)  # which estimator, bandwidths
    # The delete-one-segment jackknife (`_covariance.segment_jackknife`) and the HAC alone,
    # physical units; covariance_robust is the HAC widened to the jackknife (`widened`).
    covariance_jackknife: np.ndarray | None = None
    covariance_hac: np.ndarray | None = None
    # Where the fit started (unconstrained, nuisance zero), where bootstrap refits start.
    x0: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)
    # name -> {std, bias, corrected, ci95} of the residual bootstrap (`_bootstrap`), if run.
    bootstrap: dict[str, dict] | None = None
    # Whether the model describes the trials (`_adequacy.assess`): verdict, per-trial problems.
    adequacy: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class IdentifyResult:
    """What `identify` found; `result_document` turns it into MODEL.json."""

    joint: str
    chosen: ModelFit
    fits: dict[str, ModelFit]
    validation: list[dict]
    frequency_response: dict[str, dict]
    controller: dict | None
    notes: list[str]
    wall_time: float
    # No trial applies a torque: the inertia is fixed to 1 and the torque-scaled values are
    # ratios to it (their units are per unit inertia, `diffsim._units.parameter_unit`).
    per_unit_inertia: bool = False

    @property
    def friction(self) -> str:
        return self.chosen.friction

    @property
    def values(self) -> dict[str, float]:
        return self.chosen.values

    @property
    def std(self) -> dict[str, float]:
        return self.chosen.std

    @property
    def warnings(self) -> list[str]:
        return self.chosen.warnings

    @property
    def adequacy(self) -> dict:
        return self.chosen.adequacy

    @property
    def status(self) -> str:
        """One line: the optimiser's status and the model's adequacy (never "converged" alone)."""
        optimiser = self.chosen.optimiser
        line = f"{optimiser['status']} after {optimiser['iterations']} iterations"
        verdict = self.adequacy.get("verdict")
        return f"{line}; {verdict}" if verdict else line

    @property
    def joint_model(self) -> diffsim.Joint:
        """The identified `diffsim.Joint`."""
        return diffsim.joint_from_parameters(self.values, friction=self.friction, kind=self.joint)
