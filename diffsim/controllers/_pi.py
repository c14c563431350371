"""Parallel PI position control (Tessari's inner loop, run at 2 kHz).

    tau = K_p e + K_i sum(e) T,   e = theta_ref - theta

The integral stops growing while the output is saturated (conditional integration), so a
long saturation does not wind it up.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._base import AbstractController, Sample, gain


class PI(AbstractController):
    """Attributes: kp [N m/rad], ki [N m/(rad s)], saturation [N m]."""

    kp: Float[Array, ""] = gain()
    ki: Float[Array, ""] = gain()
    saturation: Float[Array, ""] = gain(jnp.inf)

    def init(self, sample: Sample):
        return jnp.zeros_like(sample.position)

    def step(self, integral, sample: Sample, sample_period: float):
        error = sample.reference - sample.position
        candidate = integral + error * sample_period
        raw = self.kp * error + self.ki * candidate
        saturated = jnp.abs(raw) > self.saturation
        integral = jnp.where(saturated, integral, candidate)
        command = jnp.clip(self.kp * error + self.ki * integral, -self.saturation, self.saturation)
        return integral, command
