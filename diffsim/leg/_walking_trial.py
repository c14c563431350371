"""The prescribed hip motion of a walking trial (`WalkingTrial`), from the reference stride
time-scaled to a walking speed, and its periodic tables' lookup."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _model
from ._reference_gait import ReferenceGait
from ._walking_controller import table_gains


class WalkingTrial(eqx.Module):
    """The prescribed hip motion as functions of the gait phase, and the initial state.

    Each table is sampled at uniform phase over one stride, shape [phase, 3] (value and its
    first and second derivatives with respect to phase): hip thigh angle [rad], pelvis
    height [m], pelvis surge about the mean progression [m]; support: the contralateral
    leg's feed-forward vertical force [N], [phase]; reference: the reference knee and ankle
    angles [rad], [phase, 2]. stride_length [m] and period [s] set the mean progression and
    the nominal phase rate; qpos, qvel: the initial MuJoCo state [5].
    """

    hip: Float[Array, "phase 3"]
    pelvis_height: Float[Array, "phase 3"]
    pelvis_forward: Float[Array, "phase 3"]
    support: Float[Array, " phase"]
    reference: Float[Array, "phase 2"]
    stride_length: Float[Array, ""]
    qpos: Float[Array, " 5"]
    qvel: Float[Array, " 5"]
    period: float = eqx.field(static=True)
    length: int = eqx.field(static=True)
    sample_period: float = eqx.field(static=True)


def _phase_table(signal: np.ndarray) -> np.ndarray:
    """[phase, 3]: a periodic signal and its first two phase derivatives."""
    n = len(signal)
    slope = (np.roll(signal, -1) - np.roll(signal, 1)) * n / 2
    curvature = (np.roll(signal, -1) - 2 * signal + np.roll(signal, 1)) * n * n
    return np.stack([signal, slope, curvature], axis=-1)


def stride_period(reference: ReferenceGait, speed: float) -> float:
    """The nominal stride time at `speed` [s]: Table V's time-based part t_td covers the
    reference from push-off (phase phi_po) to heel strike, so T = t_td / (1 - phi_po)."""
    gains = table_gains(speed)
    phase_po = reference.push_off_phase(float(gains.push_off_angle))
    return float(gains.touchdown_time) / (1.0 - phase_po)


def walking_trial(
    reference: ReferenceGait,
    *,
    speed: float,
    strides: float,
    sample_period: float = 1e-3,
    period: float | None = None,
) -> WalkingTrial:
    """The prescribed hip motion for about `strides` strides at `speed` [m/s].

    The reference is time-scaled to the stride `period` [s] (by default `stride_period`),
    its hip excursion scaled by the ratio of stride lengths (speed x period) to the
    reference's, and its pelvis surge fitted so that this leg's stance foot, with the
    reference's angles, stays where it landed (`ReferenceGait.pelvis_forward_fit`). The
    simulation starts at heel strike.
    """
    period = stride_period(reference, speed) if period is None else period
    stretch = speed * period / (reference.belt_speed() * reference.period)
    mean_hip = float(np.mean(reference.hip))
    hip = _phase_table(mean_hip + stretch * (reference.hip - mean_hip))
    height = _phase_table(reference.pelvis_height_fit())
    forward = _phase_table(reference.pelvis_forward_fit(hip[:, 0], speed * period))
    weight = _model.BODY_MASS * _model.GRAVITY
    joints = np.stack([reference.knee, reference.ankle], axis=-1)
    rate = 1.0 / period
    # Start at heel strike with the lowest sole point on the ground.
    sole = reference.sole_height()[0]
    qpos = [forward[0, 0], -sole - _model.leg_length(), hip[0, 0], *joints[0]]
    joint_rate = (joints[1] - joints[-1]) * len(joints) / 2 * rate
    qvel = [speed + forward[0, 1] * rate, height[0, 1] * rate, hip[0, 1] * rate, *joint_rate]
    return WalkingTrial(
        hip=jnp.asarray(hip),
        pelvis_height=jnp.asarray(height),
        pelvis_forward=jnp.asarray(forward),
        support=jnp.asarray(weight - reference.grf),
        reference=jnp.asarray(joints),
        stride_length=jnp.asarray(speed * period),
        qpos=jnp.asarray(np.array(qpos)),
        qvel=jnp.asarray(np.array(qvel)),
        period=float(period),
        length=int(round(strides * period / sample_period)),
        sample_period=float(sample_period),
    )


def lookup(table, phase):
    """Periodic linear interpolation of a [phase, ...] table at `phase` (any real)."""
    n = table.shape[0]
    x = jnp.mod(phase, 1.0) * n
    k = jnp.floor(x).astype(int) % n
    w = x - jnp.floor(x)
    return (1 - w) * table[k] + w * table[(k + 1) % n]
