"""What a tuning returns, for every task: `TunedGains` (plain floats, JSON-ready through
`tune.gains_document`), with the walking tuner's own record in `WalkingDetails`."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the leg (MuJoCo MJX) is imported only when a walk is tuned
    from diffsim.leg import WalkingGains


@dataclasses.dataclass(frozen=True)
class TunedGains:
    """What `tune` found and how it checked it (plain floats, JSON-ready via `gains_document`).

    status: "feasible" (every constraint holds in the fresh check) or "infeasible";
    binding: (constraint, margin) of the worst constraint (None when feasible); gains,
    baseline: name -> value [SI]; performance, baseline_performance: the task's metrics (mean
    over samples when robust); constraints, baseline_constraints: every constraint's margin
    and verdict; robust: sample counts, shares and violating sample indices (None without
    samples); optimiser: method, iterations, residual, stop reason, multipliers; warnings:
    what a reader must know about the result; traces: before/after trajectories (none for
    walking); walking: the walking tuner's gains as `WalkingGains`, its passive start and
    the timing (None for the other tasks).

    For walking, gains and baseline are flat "STATE.JOINT.kp|kd|theta_d" names, the baseline
    is the table gains (`diffsim.leg.walking_gains`), and constraints are per state and joint.
    """

    structure: str
    task: str
    objective_name: str
    sample_period: float
    kind: str
    status: str
    binding: tuple[str, float] | None
    gains: dict[str, float]
    baseline: dict[str, float]
    performance: dict[str, float]
    baseline_performance: dict[str, float]
    constraints: dict[str, Any]
    baseline_constraints: dict[str, Any]
    robust: dict[str, Any] | None
    optimiser: dict[str, Any]
    warnings: tuple[str, ...]
    traces: dict[str, list[float]]
    walking: WalkingDetails | None = None


@dataclasses.dataclass(frozen=True)
class WalkingDetails:
    """What a walking tuning adds: speed [m/s]; gains, start, table: `WalkingGains` tuned, the
    passive start, the gains it started from (`diffsim.leg.walking_gains`: Table IV/V, adapted
    above 1.3 m/s; `adaptation` says how); start_performance: the start's RMS errors."""

    speed: float
    gains: WalkingGains
    start: WalkingGains
    table: WalkingGains
    start_performance: dict[str, float]
    adaptation: dict[str, float] = dataclasses.field(default_factory=dict)
