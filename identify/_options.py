"""How a fit is solved: the settings of `identify` that do not change the model or the data."""

from __future__ import annotations

import dataclasses
import math

from diffsim import InputError


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Solver settings of `identify` (the model, the data and the uncertainty method are its
    own arguments).

    Attributes:
        substeps: plant substeps per controller tick in the simulations.
        segment_duration: multiple-shooting segment length [s] for open-loop trials (short
            segments keep stick-slip from trapping the fit in a far local minimum).
        cutoff: low-pass cutoff [Hz] of the equation-error filter (None: 100 Hz).
        max_steps: Levenberg-Marquardt iteration limit.
        tolerance: Levenberg-Marquardt stops when a step moves every parameter by less than
            this many of its standard deviations (or lowers the cost by < 1e-6 of it).
        restarts: restart the solver along `stribeck_velocity` until no restart lowers the
            cost (`_multistart.descend`); False keeps the first optimum.
        multistart: solve from this many more starts at once (one batched solve), a scrambled
            Sobol set around the start in the transformed parameters (`_multistart.sobol_starts`),
            and keep the lowest cost; 0: the start alone.
    """

    substeps: int = 10
    segment_duration: float = 0.5
    cutoff: float | None = None
    max_steps: int = 200
    tolerance: float = 1e-2
    restarts: bool = True
    multistart: int = 0

    def __post_init__(self):
        for name in ("substeps", "max_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"{name} {value!r}: give a whole number >= 1", parameter=name)
        m = self.multistart
        if isinstance(m, bool) or not isinstance(m, int) or m < 0:
            raise InputError(
                f"multistart {m!r}: give a whole number of starts >= 0", parameter="multistart"
            )
        for name in ("segment_duration", "tolerance", "cutoff"):
            value = getattr(self, name)
            if value is None and name == "cutoff":
                continue
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InputError(f"{name} {value!r}: give a finite number > 0", parameter=name)
