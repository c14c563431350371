"""PD / impedance control (Elery eq. 1, at the joint side).

    tau = K_p (theta_d - theta) + K_d (dtheta_d - dtheta) + tau_ff

with dtheta the backward difference of the measured position (optionally low-passed). With
theta_d constant this renders a spring K_p and a damper K_d: the law Colgate and Schenkel's
passivity condition b > K_p T / 2 + |K_d| is about (`tune.passivity`).
"""

from __future__ import annotations

import equinox as eqx
from jaxtyping import Array, Float

from ._base import AbstractController, BackwardDifference, Sample, gain


class PD(AbstractController):
    """Attributes: kp [N m/rad], kd [N m s/rad], velocity filter."""

    kp: Float[Array, ""] = gain()
    kd: Float[Array, ""] = gain()
    velocity: BackwardDifference = eqx.field(default_factory=BackwardDifference)

    def init(self, sample: Sample):
        return self.velocity.init(sample.position)

    def step(self, state, sample: Sample, sample_period: float):
        state, velocity = self.velocity.step(state, sample.position, sample_period)
        command = (
            self.kp * (sample.reference - sample.position)
            + self.kd * (sample.reference_velocity - velocity)
            + sample.torque
        )
        return state, command
