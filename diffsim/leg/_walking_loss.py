"""The walking loss for tuning: RMS knee and ankle error against the reference stride."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._leg_joints import LegJoints
from ._model import ANKLE, KNEE
from ._reference_gait import ReferenceGait
from ._simulate_leg import simulate_leg
from ._walking_controller import WalkingController, WalkingGains
from ._walking_trial import WalkingTrial, walking_trial


def walking_controller(gains: WalkingGains, reference: ReferenceGait) -> WalkingController:
    """The controller with the reference stride's knee and ankle for its time-based states."""
    trajectory = np.stack([reference.knee, reference.ankle], axis=-1)
    return WalkingController(gains, jnp.asarray(trajectory))


def walking_loss(
    gains: WalkingGains,
    joints: LegJoints,
    reference: ReferenceGait,
    *,
    speed: float = 1.1,
    strides: float = 1.0,
    sample_period: float = 1e-3,
) -> Float[Array, ""]:
    """RMS knee-plus-ankle angle error [rad] of the simulated walk against the reference
    stride (both joints pooled), for tuning; differentiable w.r.t. `gains` and `joints` (see
    `diffsim.leg._simulate_leg` on events). The prescribed hip motion depends only on `speed`
    (Table V timing), not on the gains being tuned."""
    trial = walking_trial(reference, speed=speed, strides=strides, sample_period=sample_period)
    return trial_loss(gains, joints, reference, trial)


def trial_loss(gains, joints, reference, trial: WalkingTrial) -> Float[Array, ""]:
    """`walking_loss` on a given `WalkingTrial`."""
    out = simulate_leg(joints, walking_controller(gains, reference), trial)
    error = out.qpos[:, [KNEE, ANKLE]] - out.reference
    return jnp.sqrt(jnp.mean(error * error))
