"""Sensor model for synthetic data: encoder quantisation and Gaussian noise."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray


class Sensor(eqx.Module):
    """Position sensor.

    Attributes:
        resolution: one encoder count [rad or m]; 0 for a continuous reading.
        noise_std: standard deviation of additive Gaussian noise [rad or m].
    """

    resolution: Float[Array, ""] = eqx.field(default=0.0, converter=jnp.asarray)
    noise_std: Float[Array, ""] = eqx.field(default=0.0, converter=jnp.asarray)

    @classmethod
    def encoder(cls, counts_per_revolution: int, *, gear_ratio: float = 1.0, noise_std=0.0):
        """An encoder of `counts_per_revolution` on the motor, behind `gear_ratio`."""
        return cls(2 * math.pi / (counts_per_revolution * gear_ratio), noise_std)

    def measure(self, position, key: PRNGKeyArray | None = None):
        """The reading of a true position. Quantisation has zero gradient: identification
        simulates with no sensor and compares with the (quantised) measurement instead."""
        step = jnp.where(self.resolution > 0, self.resolution, 1.0)
        quantised = jnp.where(self.resolution > 0, jnp.round(position / step) * step, position)
        if key is None:
            return quantised
        return quantised + self.noise_std * jax.random.normal(
            key, jnp.shape(position), quantised.dtype
        )
