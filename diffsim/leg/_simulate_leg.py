"""Walking the knee-ankle leg on MJX: `simulate_leg` (pure JAX, vmap/grad).

The hip is prescribed: the pelvis moves forward at the walking speed (plus the recorded
surge) and the thigh follows the reference hip angle, both through a feed-forward plus stiff
PD force on heavily armatured DOFs (`diffsim.leg._model`). The hip's clock (its gait phase)
is locked to the controller (`hip_phase_rate`): it runs at the nominal rate through early
and mid-stance, slows down if push-off has not begun, and from push-off on follows the
controller's time-based phase, so the swing trajectories and the hip agree. The pelvis height
is free: the body's 75 kg ride on it, held up by the ground through this leg and, in place
of the other leg, by a force W - F_ref(phase) (body weight less what this leg carries in the
reference) plus a soft spring-damper to a pelvis height fitted to this leg. The spring-damper
is the other leg's, so it acts only by the share of the weight that leg carries: fully in
this leg's swing, fading out as F_ref rises to `SUPPORT_HANDOVER` W, and not at all in single
stance, where the body rides on this leg alone. (Acting always, its damper held the body up
by up to 340 N as the pelvis height rose after heel strike: the heel skimmed 0.5-2 mm above
the ground for 0.12 s, slid 12 cm forward, and the stance knee stayed locked straight; the
ankle then reached q_a,ms and q_a,po late, the hip's clock waited, and stance took 67-69 %
of a 1.36 s stride at 1.1 m/s.)

The diffsim joint models act at the knee and the ankle (`diffsim.leg._leg_joints`).

Gradients: everything is differentiable (forward and reverse mode; `simulate_leg`'s default
model runs one warm-started Newton iteration per step, which keeps MJX free of
`while_loop`s; `simulate_walking`, forward only, solves the contact to convergence, see
`leg_mjx_model`), and the derivatives are exact for the piecewise-smooth simulation. But contact and the
controller's state switches are events: a parameter that moves the instant of a contact
change or a state switch moves a discontinuity the derivative does not see. Soft contact
(solref 10 ms) keeps forces continuous in the state, yet heel/toe contact chatters in
stance, so the loss is smooth only between kinks (about 0.1 N m/rad apart in a stance
stiffness over 0.15 s): use derivatives for local steps, short horizons (multiple shooting)
over long trials, and finite differences or sampling where a step crosses events.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from . import _model
from ._hip_clock import hip_phase_rate
from ._leg_joints import LegJoints, joint_torque, with_joints
from ._mjx import mjx
from ._mjx_model import leg_mjx_model, mjx_promotion
from ._model import ANKLE, HIP, KNEE, PELVIS_X, PELVIS_Z
from ._walking_controller import EARLY_STANCE, TOUCHDOWN, WalkingController
from ._walking_trial import WalkingTrial, lookup

HIP_BANDWIDTH = 2 * np.pi * 10.0  # rad/s: the prescribed DOFs' PD
SUPPORT_STIFFNESS = 2.0e4  # N/m: the contralateral leg's spring to the pelvis height
SUPPORT_DAMPING = 2.0 * np.sqrt(SUPPORT_STIFFNESS * _model.BODY_MASS)  # N s/m, critical
SUPPORT_HANDOVER = 0.2  # share of body weight on this leg (reference) that ends the spring


class LegTrajectory(eqx.Module):
    """What happened, at the start of each tick: qpos, qvel [time, 5] (pelvis_x, pelvis_z
    [m], hip, knee, ankle [rad]); torque: knee and ankle actuator torque after saturation
    [N m], [time, 2]; grf: vertical ground reaction force [N]; state: controller state;
    phase: the hip's gait phase, unwrapped (stride count + phase) [1]; reference: the
    reference knee and ankle angles at that phase [rad], [time, 2]."""

    qpos: Float[Array, "time 5"]
    qvel: Float[Array, "time 5"]
    torque: Float[Array, "time 2"]
    grf: Float[Array, " time"]
    state: Int[Array, " time"]
    phase: Float[Array, " time"]
    reference: Float[Array, "time 2"]


def _drive(reference, position, velocity, armature):
    """Feed-forward plus PD force that makes an armatured DOF follow its reference."""
    w = HIP_BANDWIDTH
    value, rate, accel = reference
    return armature * (accel + w * w * (value - position) + 2 * w * (rate - velocity))


def simulate_leg(
    joints: LegJoints,
    controller: WalkingController,
    trial: WalkingTrial,
    *,
    substeps: int = 1,
    model: mjx.Model | None = None,
) -> LegTrajectory:
    """Walk the leg through `trial` under the finite-state impedance controller.

    A `lax.scan` over controller ticks (`substeps` MJX steps of sample_period / substeps
    each); pure in `joints`, `controller` and `trial`, so vmap and grad apply. Each tick is
    rematerialised in reverse mode (`jax.checkpoint`). The hip's clock is locked to the
    controller (`hip_phase_rate`).
    """
    if joints.knee.drive.delay or joints.ankle.drive.delay:
        raise NotImplementedError("drive delay is not modelled on the leg")
    period = trial.sample_period
    base = leg_mjx_model(period / substeps) if model is None else model
    model = with_joints(base, joints)
    dtype = model.dof_armature.dtype
    trial = jax.tree.map(lambda a: a.astype(dtype) if eqx.is_inexact_array(a) else a, trial)
    with mjx_promotion():
        data = mjx.make_data(model)
    data = data.replace(qpos=trial.qpos, qvel=trial.qvel)
    phase_po = controller.push_off_phase()
    legs = jnp.array([KNEE, ANKLE])
    cstate = controller.init(data.qpos[legs])
    armature = _model.PRESCRIBED_ARMATURE
    zero = jnp.zeros((), dtype)

    @jax.checkpoint
    def tick(carry, _):
        data, cstate, strides, stride_phase = carry
        q, v = data.qpos, data.qvel
        previous = cstate.state
        cstate, command = controller.step(cstate, q[legs], v[legs], period, phase_po)
        # A new stride begins where the controller re-enters early stance.
        new_stride = (previous == TOUCHDOWN) & (cstate.state == EARLY_STANCE)
        strides = strides + new_stride.astype(strides.dtype)
        stride_phase = jnp.where(new_stride, stride_phase - 1.0, stride_phase)
        rate = hip_phase_rate(
            cstate.state, cstate.time, stride_phase, controller.gains, phase_po, trial.period
        )
        phase = strides + stride_phase

        def prescribed(table):  # value, rate, acceleration in time (phase-rate changes aside)
            value, slope, curvature = lookup(table, stride_phase)
            return jnp.stack([value, slope * rate, curvature * rate * rate])

        hip, height = prescribed(trial.hip), prescribed(trial.pelvis_height)
        forward = prescribed(trial.pelvis_forward)
        forward = forward.at[:2].add(trial.stride_length * jnp.stack([phase, rate]))
        support = lookup(trial.support, stride_phase)
        knee_cmd, knee_passive = joint_torque(joints.knee, command[0], q[KNEE], v[KNEE])
        ankle_cmd, ankle_passive = joint_torque(joints.ankle, command[1], q[ANKLE], v[ANKLE])
        # The contralateral leg holds the pelvis height only by the share of the weight it
        # carries: in this leg's single stance the body rides on this leg alone.
        weight = _model.BODY_MASS * _model.GRAVITY
        share = jnp.clip(1.0 - (weight - support) / (SUPPORT_HANDOVER * weight), 0.0, 1.0)
        vertical = support + share * (
            SUPPORT_STIFFNESS * (height[0] - _model.leg_length() - q[PELVIS_Z])
            + SUPPORT_DAMPING * (height[1] - v[PELVIS_Z])
        )
        forces = jnp.stack(
            [
                _drive(forward, q[PELVIS_X], v[PELVIS_X], armature["pelvis_x"]),
                vertical,
                _drive(hip, q[HIP], v[HIP], armature["hip"]),
                knee_cmd + knee_passive,
                ankle_cmd + ankle_passive,
            ]
        ).astype(dtype)
        start = data
        data = data.replace(qfrc_applied=forces)
        with mjx_promotion():
            for _ in range(substeps):
                data = mjx.step(model, data)
        # The pelvis_z DOF is a world-vertical slide at the root: its constraint force is
        # the total vertical contact force (joint limits act on their own DOF only).
        grf = data.qfrc_constraint[PELVIS_Z]
        reference = lookup(trial.reference, stride_phase)
        out = (start.qpos, start.qvel, jnp.stack([knee_cmd, ankle_cmd]), grf, cstate.state)
        next_carry = (data, cstate, strides, stride_phase + rate * period)
        return next_carry, out + (phase, reference)

    carry = (data, cstate, zero, zero)
    _, out = jax.lax.scan(tick, carry, None, length=trial.length)
    return LegTrajectory(*out)
