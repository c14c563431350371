"""The controller interface: a discrete-time law sampled every `sample_period`.

A controller is an immutable `eqx.Module` whose gains are array leaves (so tuning can
differentiate through them) with two pure methods, after brax's `init`/`step`:

    state = controller.init(sample)
    state, command = controller.step(state, sample, sample_period)

`command` is the joint-side actuator torque [N m or N] held by a zero-order hold until the
next tick. `Sample` is what the controller reads at a tick.
"""

from __future__ import annotations

import abc
from typing import Any, NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

Scalar = Float[Array, ""]


class Sample(NamedTuple):
    """What a controller sees at one tick (SI units, joint side).

    position: measured joint position (after the sensor model) [rad or m].
    reference: desired position [rad or m].
    reference_velocity: desired velocity [rad/s or m/s].
    torque: feed-forward, open-loop or desired torque, depending on the law [N m or N].
    external: measured interaction torque from the human or load [N m or N].
    """

    position: Scalar
    reference: Scalar
    reference_velocity: Scalar
    torque: Scalar
    external: Scalar


class AbstractController(eqx.Module):
    """Base of every controller; subclasses are final."""

    @abc.abstractmethod
    def init(self, sample: Sample) -> Any:
        """The state before the first tick."""

    @abc.abstractmethod
    def step(self, state: Any, sample: Sample, sample_period: float) -> tuple[Any, Scalar]:
        """One tick: the new state and the commanded joint torque."""


def gain(default: float | None = None):
    """An array-leaf gain field."""
    if default is None:
        return eqx.field(converter=jnp.asarray)
    return eqx.field(default=default, converter=jnp.asarray)


class BackwardDifference(eqx.Module):
    """Velocity estimate (q_k - q_{k-1}) / T, optionally through a first-order low-pass.

    `cutoff` [Hz] sets the filter pole exp(-2 pi cutoff T); infinity means no filter.
    """

    cutoff: Scalar = gain(jnp.inf)

    def init(self, position: Scalar) -> tuple[Scalar, Scalar]:
        return position, jnp.zeros_like(position)

    def step(self, state, position: Scalar, sample_period: float):
        previous, filtered = state
        raw = (position - previous) / sample_period
        pole = jnp.exp(-2 * jnp.pi * self.cutoff * sample_period)
        velocity = pole * filtered + (1 - pole) * raw
        return (position, velocity), velocity
