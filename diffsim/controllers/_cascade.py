"""The cascaded position-velocity loop of the EMPS benchmark (Janot et al., 2019, eq. 6).

    nu = k_p k_v (q_r - q) - k_v dq,   dq(k) = (q_f(k) - q_f(k-1)) / T,
    q_f(k) = (q(k) + q(k-1)) / 2,      F = g_tau sat(nu)

nu is a voltage saturated at +-`saturation`; g_tau is the drive gain [N/V].
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._base import AbstractController, Sample, gain


class Cascade(AbstractController):
    """Attributes: kp [1/s], kv [V s/m], drive_gain [N/V], saturation [V]."""

    kp: Float[Array, ""] = gain()
    kv: Float[Array, ""] = gain()
    drive_gain: Float[Array, ""] = gain(1.0)
    saturation: Float[Array, ""] = gain(jnp.inf)

    def init(self, sample: Sample):
        return sample.position, sample.position  # q(k-1), q_f(k-1)

    def step(self, state, sample: Sample, sample_period: float):
        previous, previous_filtered = state
        filtered = 0.5 * (sample.position + previous)
        velocity = (filtered - previous_filtered) / sample_period
        voltage = self.kp * self.kv * (sample.reference - sample.position) - self.kv * velocity
        voltage = jnp.clip(voltage, -self.saturation, self.saturation)
        return (sample.position, filtered), self.drive_gain * voltage
