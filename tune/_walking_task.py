"""The walking task: what `tune.tune(leg_joints, WalkingTask(...))` tunes the leg's
finite-state controller for (the gait, how much of it counts, the controller tick).

Passivity margin and the human it is coupled to come from `tune.Constraints`; iterations,
checkpoints and the central-difference settings from `tune.Solver` (`Solver.walking`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the leg (MuJoCo MJX) is imported only when a walk is tuned
    from diffsim.leg import ReferenceGait, WalkingGains

SUBJECTS = ("able-bodied", "amputee")


@dataclasses.dataclass(frozen=True)
class WalkingTask:
    """Track the reference gait with the walking controller's per-state gains.

    Attributes:
        speed: walking speed [m/s] (Table V, 0.9 to 1.6).
        subject: Table V's rows, "able-bodied" or "amputee".
        reference: the reference stride (None: the shipped one).
        strides: strides in the objective; settle: strides walked before it counts.
        sample_period: controller tick = MuJoCo step [s].
        start: gains to start from (None: `diffsim.leg.walking_gains(speed, subject)`, Table
            IV/V adapted to this leg above 1.3 m/s), projected onto the passive set first.
    """

    speed: float = 1.1
    subject: str = "able-bodied"
    reference: ReferenceGait | None = None
    strides: float = 1.0
    settle: float = 0.0
    sample_period: float = 1e-3
    start: WalkingGains | None = None

    kind = "walking"  # beside `tune.Task.kind`: what GAINS.json calls the task

    def __post_init__(self):
        if not (math.isfinite(self.strides) and self.strides > 0):
            raise ValueError(f"strides must be a finite number > 0, got {self.strides}")
        if not (math.isfinite(self.settle) and self.settle >= 0):
            raise ValueError(f"settle must be a finite number >= 0, got {self.settle}")
        if not (math.isfinite(self.sample_period) and self.sample_period > 0):
            raise ValueError(f"sample_period must be > 0, got {self.sample_period}")
        if self.subject not in SUBJECTS:
            raise ValueError(f"subject must be one of {SUBJECTS}, got {self.subject!r}")
