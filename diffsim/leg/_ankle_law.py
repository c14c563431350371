"""The ankle testbed's walking impedance law (Caputo and Collins).

    tau_d = -k(phi, theta_p) (theta_p - theta_0(phi)),     theta_p = theta + t_pred dtheta

a stiffening spring, piecewise linear in angle and constant within a phase phi: slope k_1 up
to a break angle, k_2 beyond it (continuous in angle). The prediction term theta_p stands in
for theta to make up for the drive's command lag (16 ms on the testbed). Phases, in order:

| phase | leaves when |
|---|---|
| dorsiflexion (early stance) | the ankle starts to plantarflex (dtheta < 0) while dorsiflexed |
| plantarflexion (late stance, push-off) | the foot leaves the ground |
| swing (ankle repositioned) | the foot touches the ground |

Changing the plantarflexion phase's k and theta_0 sets the net work per step. Signs:
dorsiflexion positive [rad], torque positive towards dorsiflexion [N m]. The default numbers
are illustrative (the paper's figure values are not in PAPERS.md).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

DORSIFLEXION, PLANTARFLEXION, SWING = range(3)
PHASES = ("dorsiflexion", "plantarflexion", "swing")

Scalar = Float[Array, ""]


def _leaf(value):
    return eqx.field(default=value, converter=jnp.asarray)


class AnkleLaw(eqx.Module):
    """Attributes (rows dorsiflexion, plantarflexion, swing):
    stiffness: (k_1, k_2) [N m/rad], shape [3, 2];
    equilibrium: theta_0 [rad], shape [3];
    break_angle: where k_1 turns into k_2 [rad], shape [3];
    prediction_time: t_pred [s].
    """

    stiffness: Float[Array, "3 2"] = _leaf(((150.0, 450.0), (300.0, 600.0), (20.0, 20.0)))
    equilibrium: Float[Array, " 3"] = _leaf((0.0, -0.15, 0.05))
    break_angle: Float[Array, " 3"] = _leaf((0.1, 0.1, 1.0))
    prediction_time: Scalar = _leaf(0.016)

    def torque(self, phase: Int[Array, ""], angle: ArrayLike, velocity: ArrayLike) -> Scalar:
        """tau_d [N m] in `phase` at ankle `angle` [rad] and `velocity` [rad/s]."""
        predicted = angle + self.prediction_time * velocity
        k1, k2 = self.stiffness[phase, 0], self.stiffness[phase, 1]
        theta0, brk = self.equilibrium[phase], self.break_angle[phase]
        # Continuous at the break: the k_2 branch starts from the k_1 branch's torque there.
        soft = -k1 * (predicted - theta0)
        stiff = -k1 * (brk - theta0) - k2 * (predicted - brk)
        return jnp.where(predicted <= brk, soft, stiff)

    def init(self) -> Int[Array, ""]:
        """Start in swing; the first contact begins dorsiflexion."""
        return jnp.asarray(SWING)

    def step(self, phase, angle, velocity, contact) -> tuple[Int[Array, ""], Scalar]:
        """One tick: (new phase, ankle torque [N m]); `contact`: the foot is on the ground."""
        leave = jnp.select(
            [phase == DORSIFLEXION, phase == PLANTARFLEXION],
            [(velocity < 0) & (angle > 0), ~contact],
            contact,
        )
        phase = jnp.where(leave, (phase + 1) % 3, phase)
        return phase, self.torque(phase, angle, velocity)
