"""What a tuning run must respect and how hard it tries: small frozen option objects.

`Constraints` says what every result must meet (passivity margin, coupled-stability margins,
the share of posterior samples, the gain boxes); `Solver` how the optimiser runs (iterations,
tolerance, checkpoints), with `WalkingSolver` the settings only the walking tuner has (its
central-difference gradient and line search). Torque and velocity limits belong to the task
(`tune.Task`). All are hashable, so they key compiled programs and checkpoints.
"""

from __future__ import annotations

import dataclasses
import math
import os

from ._loop import StabilityRequirement

HUMAN_STIFFNESS = (100.0, 1000.0, 10000.0)
MARGIN_SHARE = 0.1  # default passivity margin: this share of the joint's damping


def default_margin(damping: float) -> float:
    """The passivity margin delta [N m s/rad] used unless one is given: 10 % of b."""
    return MARGIN_SHARE * float(damping)


@dataclasses.dataclass(frozen=True)
class Constraints:
    """What tuned gains must meet.

    Attributes:
        margin: passivity margin delta [N m s/rad]: K_p (T/2 + T_d) + |K_d| <= b - delta;
            None: `default_margin` of the joint's damping.
        stability: coupled-stability requirement (human stiffnesses, gain and phase margins).
        fraction: share of posterior samples every constraint must hold for.
        bounds: (name, (lower, upper)) pairs overriding `default_bounds`.
        human_damping: B_h [N m s/rad] of the person coupled to the leg (walking tuning: its
            coupled-stability roots; the single-joint tasks' stability requirement couples a
            pure spring, so they refuse any other value).
    """

    margin: float | None = None
    stability: StabilityRequirement = StabilityRequirement()
    fraction: float = 0.99
    bounds: tuple[tuple[str, tuple[float, float]], ...] = ()
    human_damping: float = 0.0

    def __post_init__(self):
        if self.margin is not None and not (math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {self.margin}")
        if not 0 < self.fraction <= 1:
            raise ValueError(f"fraction must be in (0, 1], got {self.fraction}")
        if not (math.isfinite(self.human_damping) and self.human_damping >= 0):
            raise ValueError(
                f"human_damping must be a finite number >= 0, got {self.human_damping}"
            )


@dataclasses.dataclass(frozen=True)
class WalkingSolver:
    """The walking tuner's own settings (`tune.WalkingTask`; see `tune._walking_solve`).

    Attributes:
        step: central-difference half-width, as a fraction of each parameter's box (the
            slope of the loss smoothed over that width: contact makes it kinked far finer).
        maxls: backtracking line-search steps per iteration.
        stability_weight: weight of the penalty on log |z|max > 0 (coupled stability).
        tol: the gradient-mapping error (jaxopt's, in the scaled coordinates) below which the
            projected step is taken as zero: converged on the smoothed loss.
    """

    step: float = 0.05
    maxls: int = 6
    stability_weight: float = 1e3
    tol: float = 1e-6

    def __post_init__(self):
        if not (0 < self.step <= 1 and self.tol > 0 and self.stability_weight >= 0):
            raise ValueError(
                f"step must be in (0, 1], tol > 0 and stability_weight >= 0, got {self}"
            )
        if self.maxls < 1:
            raise ValueError(f"maxls must be at least 1, got {self.maxls}")


@dataclasses.dataclass(frozen=True)
class Solver:
    """How the optimiser runs.

    Attributes:
        maxiter: projected-gradient iterations in all (over every multiplier update).
        tol: the projected-gradient residual (gains scaled by their boxes, objective by the
            baseline's) below which a feasible point is a stationary point: converged.
        inner_maxiter: iterations between multiplier updates at most.
        checkpoint: `.npz` the optimiser's state is written to (atomically) every
            `checkpoint_every` iterations and at the end; `resume` continues from it with
            the iterates an uninterrupted run takes.
        walking: the walking tuner's gradient, line search and tolerance (it uses these in
            place of `tol` and `inner_maxiter`, which belong to the augmented Lagrangian).
        samples: with a posterior, the optimiser works on at most this many of its samples
            (`tune._subset.optimise_subset`: the lowest-damping ones, the inertia extremes,
            a stratification of the rest); None: all. The verification always uses all.
    """

    maxiter: int = 100
    tol: float = 1e-3
    inner_maxiter: int = 10
    checkpoint: str | os.PathLike | None = None
    checkpoint_every: int = 10
    resume: bool = False
    walking: WalkingSolver = WalkingSolver()
    samples: int | None = None

    def __post_init__(self):
        if self.samples is not None and self.samples < 1:
            raise ValueError(f"samples must be at least 1 (or None: all), got {self.samples}")
        if self.maxiter < 1 or self.checkpoint_every < 1 or self.inner_maxiter < 1:
            raise ValueError("maxiter, inner_maxiter and checkpoint_every must be at least 1")
        if not self.tol > 0:
            raise ValueError(f"tol must be > 0, got {self.tol}")
        if self.resume and self.checkpoint is None:
            raise ValueError("resume needs a checkpoint file")
