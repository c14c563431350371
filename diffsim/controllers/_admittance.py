"""Admittance control by Tustin's rule (Tessari eq. 12).

The measured interaction torque T drives a virtual spring-damper whose deflection is added to
the position reference of an inner position loop:

    theta_ref = theta_0 + theta_dyn,   theta_dyn = T / (beta s + k)   (J = 0)

discretised with s = 2 f_s (1 - z^-1) / (1 + z^-1):

    theta_dyn(k) = [T(k) + T(k-1)] / (2 f_s beta + k)
                   - theta_dyn(k-1) (k - 2 f_s beta) / (2 f_s beta + k).
"""

from __future__ import annotations

import dataclasses

from jaxtyping import Array, Float

from ._base import AbstractController, Sample, gain


class Admittance(AbstractController):
    """Attributes: stiffness k [N m/rad], damping beta [N m s/rad], inner position loop."""

    stiffness: Float[Array, ""] = gain()
    damping: Float[Array, ""] = gain()
    inner: AbstractController = dataclasses.field(kw_only=True)

    def init(self, sample: Sample):
        zero = sample.external * 0.0
        return sample.external, zero, self.inner.init(sample)

    def step(self, state, sample: Sample, sample_period: float):
        previous_torque, previous_deflection, inner_state = state
        two_fs_beta = 2.0 * self.damping / sample_period
        denominator = two_fs_beta + self.stiffness
        deflection = (sample.external + previous_torque) / denominator - previous_deflection * (
            self.stiffness - two_fs_beta
        ) / denominator
        inner_sample = sample._replace(reference=sample.reference + deflection)
        inner_state, command = self.inner.step(inner_state, inner_sample, sample_period)
        return (sample.external, deflection, inner_state), command
