"""Torque control through a velocity command (Caputo and Collins), with a prediction term.

A velocity-controlled motor drives the joint through a series spring k_s (Bowden cable and
leaf spring): the measured torque is tau = k_s (theta_m - theta). The law commands the motor
velocity

    omega_m = K_p (tau_d - tau),   theta_m(k+1) = theta_m(k) + T omega_m

toward a desired torque from an impedance law evaluated at the predicted angle
theta_p = theta + t_pred dtheta (compensating the command lag):

    tau_d = tau_ff + stiffness (theta_0 - theta_p).

The spring torque is held over the tick like any command (zero-order hold).
"""

from __future__ import annotations

import equinox as eqx
from jaxtyping import Array, Float

from ._base import AbstractController, BackwardDifference, Sample, gain


class TorqueControl(AbstractController):
    """Attributes: kp [rad/(s N m)], prediction_time t_pred [s], spring_stiffness k_s
    [N m/rad], stiffness of the impedance law [N m/rad]."""

    kp: Float[Array, ""] = gain()
    spring_stiffness: Float[Array, ""] = gain()
    prediction_time: Float[Array, ""] = gain(0.0)
    stiffness: Float[Array, ""] = gain(0.0)
    velocity: BackwardDifference = eqx.field(default_factory=BackwardDifference)

    def init(self, sample: Sample):
        return self.velocity.init(sample.position), sample.position  # motor angle, joint side

    def step(self, state, sample: Sample, sample_period: float):
        velocity_state, motor = state
        velocity_state, velocity = self.velocity.step(
            velocity_state, sample.position, sample_period
        )
        predicted = sample.position + self.prediction_time * velocity
        desired = sample.torque + self.stiffness * (sample.reference - predicted)
        measured = self.spring_stiffness * (motor - sample.position)
        motor = motor + sample_period * self.kp * (desired - measured)
        return (velocity_state, motor), measured
