"""Friction feed-forward (Tessari eq. 13): i_c = K_f sign(dtheta) added to the command.

Here K_f is at the joint side [N m]; the velocity is the backward difference of the measured
position. Below `deadband` [rad/s] the feed-forward is off, so encoder chatter at rest does
not inject a square wave of torque.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._base import AbstractController, BackwardDifference, Sample, gain


class FrictionFeedforward(AbstractController):
    """Attributes: kf [N m], deadband [rad/s], inner controller."""

    kf: Float[Array, ""] = gain()
    deadband: Float[Array, ""] = gain(0.0)
    inner: AbstractController = dataclasses.field(kw_only=True)
    velocity: BackwardDifference = eqx.field(default_factory=BackwardDifference)

    def init(self, sample: Sample):
        return self.velocity.init(sample.position), self.inner.init(sample)

    def step(self, state, sample: Sample, sample_period: float):
        velocity_state, inner_state = state
        velocity_state, velocity = self.velocity.step(
            velocity_state, sample.position, sample_period
        )
        inner_state, command = self.inner.step(inner_state, sample, sample_period)
        moving = jnp.abs(velocity) > self.deadband
        command = command + jnp.where(moving, self.kf * jnp.sign(velocity), 0.0)
        return (velocity_state, inner_state), command
