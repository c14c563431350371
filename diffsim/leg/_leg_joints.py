"""The diffsim joint models at the knee and the ankle of the leg, and how they act on MJX:

- reflected and extra inertia (`Joint.total_inertia`) -> MJCF armature;
- viscous friction (`Joint.total_damping`) -> MJCF damping (implicit in MuJoCo's Euler);
- Coulomb / Stribeck friction (`diffsim.friction` steady-state curves, LuGre by its steady
  state) -> an applied torque, smoothed by tanh(v / SMOOTHING_VELOCITY): at the leg level a
  smooth law is accepted; it creeps under loads below breakaway (unlike `diffsim.simulate`);
- offset, cogging and hard stops (`Joint`) -> applied torques; the drive's torque limit by
  `Joint.saturate`; `Joint.gravity` must stay 0 (MuJoCo adds the links' gravity).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .. import friction
from .._joint import Drive, Joint
from ._mjx import mjx
from ._model import ANKLE, KNEE

SMOOTHING_VELOCITY = 0.05  # rad/s: tanh width of the leg's Coulomb friction


class LegJoints(eqx.Module):
    """The diffsim joint models at the knee and the ankle."""

    knee: Joint
    ankle: Joint


def elery_joints(**knee_fields) -> LegJoints:
    """Elery et al.'s actuators: 22:1, reflected inertia 0.0696 kg m^2 and damping
    0.4169 N m s/rad (Appendix A), knee Coulomb 0.2 N m, ankle backdrive 3 N m taken as
    Coulomb, torque limits 120 N m (knee) and 130 N m (ankle); `knee_fields` overrides the
    knee's (e.g. damping=, coulomb=)."""
    n = 22.0

    def joint(coulomb=0.0, limit=None, **fields):
        drive = Drive(gear_ratio=n, motor_inertia=0.0696 / n**2, torque_limit=limit)
        values = dict(inertia=0.0, damping=0.4169, coulomb=coulomb, friction="coulomb")
        values.update(fields)
        return Joint(drive=drive, **values)

    knee_fields = {"coulomb": 0.2} | knee_fields
    return LegJoints(knee=joint(limit=120.0, **knee_fields), ankle=joint(3.0, 130.0))


def with_joints(model: mjx.Model, joints: LegJoints) -> mjx.Model:
    """The MJX model with the joints' inertia (armature) and viscous damping at knee, ankle."""
    dofs = jnp.array([KNEE, ANKLE])
    armature = jnp.stack([joints.knee.total_inertia, joints.ankle.total_inertia])
    damping = jnp.stack([joints.knee.total_damping, joints.ankle.total_damping])
    return model.replace(
        dof_armature=model.dof_armature.at[dofs].set(armature.astype(model.dof_armature.dtype)),
        dof_damping=model.dof_damping.at[dofs].set(damping.astype(model.dof_damping.dtype)),
    )


def joint_torque(joint: Joint, command, position, velocity):
    """Actuator command saturated, plus the joint's friction (smoothed), offset, cogging and
    stop torques [N m]; the viscous part is MuJoCo's damping."""
    model = friction.model(joint.friction)
    # The steady-state curve gives magnitude x sign(v); take the magnitude at |v| (never 0,
    # so Stribeck's static level is reached smoothly) and smooth the sign.
    speed = jnp.sqrt(velocity * velocity + 1e-12)
    magnitude = model.steady_state(joint, speed)
    slip = magnitude * jnp.tanh(velocity / SMOOTHING_VELOCITY)
    passive = (
        joint.conservative_torque(position)
        + joint.stop_torque(position, velocity)
        - joint.offset
        - slip
    )
    return joint.saturate(command), passive
