"""Walking the knee-ankle leg on MJX: `simulate_leg` (pure JAX, vmap/grad), `simulate_walking`
(-> Recording) and `walking_loss` (for tuning).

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

The diffsim joint models act at the knee and the ankle:
- reflected and extra inertia (`Joint.total_inertia`) -> MJCF armature;
- viscous friction (`Joint.total_damping`) -> MJCF damping (implicit in MuJoCo's Euler);
- Coulomb / Stribeck friction (`diffsim.friction` steady-state curves, LuGre by its steady
  state) -> an applied torque, smoothed by tanh(v / SMOOTHING_VELOCITY): at the leg level a
  smooth law is accepted; it creeps under loads below breakaway (unlike `diffsim.simulate`);
- offset, cogging and hard stops (`Joint`) -> applied torques; the drive's torque limit by
  `Joint.saturate`; `Joint.gravity` must stay 0 (MuJoCo adds the links' gravity).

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

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .. import friction
from .._joint import Drive, Joint
from . import _model
from ._mjx import mjx
from ._model import ANKLE, HIP, KNEE, PELVIS_X, PELVIS_Z
from ._reference_gait import ReferenceGait
from ._walking_controller import (
    EARLY_STANCE,
    MID_STANCE,
    TOUCHDOWN,
    WalkingController,
    WalkingGains,
    table_gains,
)

SMOOTHING_VELOCITY = 0.05  # rad/s: tanh width of the leg's Coulomb friction
HIP_BANDWIDTH = 2 * np.pi * 10.0  # rad/s: the prescribed DOFs' PD
SUPPORT_STIFFNESS = 2.0e4  # N/m: the contralateral leg's spring to the pelvis height
SUPPORT_DAMPING = 2.0 * np.sqrt(SUPPORT_STIFFNESS * _model.BODY_MASS)  # N s/m, critical
SUPPORT_HANDOVER = 0.2  # share of body weight on this leg (reference) that ends the spring
CONVERGED_ITERATIONS = 4  # constraint solver iterations of walking trials (8: same strides)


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


class WalkingTrial(eqx.Module):
    """The prescribed hip motion as functions of the gait phase, and the initial state.

    Each table is sampled at uniform phase over one stride, shape [phase, 3] (value and its
    first and second derivatives with respect to phase): hip thigh angle [rad], pelvis
    height [m], pelvis surge about the mean progression [m]; support: the contralateral
    leg's feed-forward vertical force [N], [phase]; reference: the reference knee and ankle
    angles [rad], [phase, 2]. stride_length [m] and period [s] set the mean progression and
    the nominal phase rate; qpos, qvel: the initial MuJoCo state [5].
    """

    hip: Float[Array, "phase 3"]
    pelvis_height: Float[Array, "phase 3"]
    pelvis_forward: Float[Array, "phase 3"]
    support: Float[Array, " phase"]
    reference: Float[Array, "phase 2"]
    stride_length: Float[Array, ""]
    qpos: Float[Array, " 5"]
    qvel: Float[Array, " 5"]
    period: float = eqx.field(static=True)
    length: int = eqx.field(static=True)
    sample_period: float = eqx.field(static=True)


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


def _phase_table(signal: np.ndarray) -> np.ndarray:
    """[phase, 3]: a periodic signal and its first two phase derivatives."""
    n = len(signal)
    slope = (np.roll(signal, -1) - np.roll(signal, 1)) * n / 2
    curvature = (np.roll(signal, -1) - 2 * signal + np.roll(signal, 1)) * n * n
    return np.stack([signal, slope, curvature], axis=-1)


def stride_period(reference: ReferenceGait, speed: float) -> float:
    """The nominal stride time at `speed` [s]: Table V's time-based part t_td covers the
    reference from push-off (phase phi_po) to heel strike, so T = t_td / (1 - phi_po)."""
    gains = table_gains(speed)
    phase_po = reference.push_off_phase(float(gains.push_off_angle))
    return float(gains.touchdown_time) / (1.0 - phase_po)


def walking_trial(
    reference: ReferenceGait,
    *,
    speed: float,
    strides: float,
    sample_period: float = 1e-3,
    period: float | None = None,
) -> WalkingTrial:
    """The prescribed hip motion for about `strides` strides at `speed` [m/s].

    The reference is time-scaled to the stride `period` [s] (by default `stride_period`),
    its hip excursion scaled by the ratio of stride lengths (speed x period) to the
    reference's, and its pelvis surge fitted so that this leg's stance foot, with the
    reference's angles, stays where it landed (`ReferenceGait.pelvis_forward_fit`). The
    simulation starts at heel strike.
    """
    period = stride_period(reference, speed) if period is None else period
    stretch = speed * period / (reference.belt_speed() * reference.period)
    mean_hip = float(np.mean(reference.hip))
    hip = _phase_table(mean_hip + stretch * (reference.hip - mean_hip))
    height = _phase_table(reference.pelvis_height_fit())
    forward = _phase_table(reference.pelvis_forward_fit(hip[:, 0], speed * period))
    weight = _model.BODY_MASS * _model.GRAVITY
    joints = np.stack([reference.knee, reference.ankle], axis=-1)
    rate = 1.0 / period
    # Start at heel strike with the lowest sole point on the ground.
    sole = reference.sole_height()[0]
    qpos = [forward[0, 0], -sole - _model.leg_length(), hip[0, 0], *joints[0]]
    joint_rate = (joints[1] - joints[-1]) * len(joints) / 2 * rate
    qvel = [speed + forward[0, 1] * rate, height[0, 1] * rate, hip[0, 1] * rate, *joint_rate]
    return WalkingTrial(
        hip=jnp.asarray(hip),
        pelvis_height=jnp.asarray(height),
        pelvis_forward=jnp.asarray(forward),
        support=jnp.asarray(weight - reference.grf),
        reference=jnp.asarray(joints),
        stride_length=jnp.asarray(speed * period),
        qpos=jnp.asarray(np.array(qpos)),
        qvel=jnp.asarray(np.array(qvel)),
        period=float(period),
        length=int(round(strides * period / sample_period)),
        sample_period=float(sample_period),
    )


def _lookup(table, phase):
    """Periodic linear interpolation of a [phase, ...] table at `phase` (any real)."""
    n = table.shape[0]
    x = jnp.mod(phase, 1.0) * n
    k = jnp.floor(x).astype(int) % n
    w = x - jnp.floor(x)
    return (1 - w) * table[k] + w * table[(k + 1) % n]


@functools.lru_cache(maxsize=8)
def leg_mjx_model(
    timestep: float = 1e-3, friction_coefficient: float = 1.0, iterations: int = 1
) -> mjx.Model:
    """The MJX model of the leg (cached per timestep [s], ground friction [1] and constraint
    solver iterations: 1 is reverse-differentiable, `CONVERGED_ITERATIONS` converges the
    contact; see `diffsim.leg.leg_mjcf`).

    Built as concrete arrays even when first asked for under a trace, so the cache never
    holds a tracer."""
    with jax.ensure_compile_time_eval(), _mjx_promotion():
        model = _model.leg_model(
            timestep=timestep, friction=friction_coefficient, iterations=iterations
        )
        return mjx.put_model(model)


def _mjx_promotion():
    """MJX mixes dtypes (bool masks with floats); under a caller's strict promotion (the
    tests') it needs the standard rules, locally (no global setting is changed)."""
    return jax.numpy_dtype_promotion("standard")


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


def _drive(reference, position, velocity, armature):
    """Feed-forward plus PD force that makes an armatured DOF follow its reference."""
    w = HIP_BANDWIDTH
    value, rate, accel = reference
    return armature * (accel + w * w * (value - position) + 2 * w * (rate - velocity))


HIP_WAIT = 0.1  # phase past phi_po by which the hip has slowed to wait for push-off [1]
HIP_CREEP = 0.25  # share of the nominal phase rate the waiting hip keeps [1]
HIP_COUPLING = 20.0  # 1/s: how fast the hip's phase catches up with the controller's


def hip_phase_rate(state, time, stride_phase, gains: WalkingGains, phase_po, period: float):
    """d(phase)/dt of the hip's clock [1/s], locked to the controller.

    In early and mid-stance the hip runs at the nominal 1 / period, slowing to HIP_CREEP of
    it HIP_WAIT past phi_po until the ankle triggers push-off (never to a stop: the body's
    progress is what dorsiflexes the ankle, and a stopped hip left the ankle short of
    q_a,po for good at 1.6 m/s); from push-off on it follows the
    controller's time-based phase phi_po + (1 - phi_po) t / t_td (so the swing trajectories
    and the hip agree and heel strike ends the touchdown state), pulled in by HIP_COUPLING.
    Where a prosthesis user adapts to the device, this is the adaptation.
    """
    stance = state <= MID_STANCE
    waiting = jnp.clip((phase_po + HIP_WAIT - stride_phase) / HIP_WAIT, HIP_CREEP, 1.0)
    timed_rate = (1.0 - phase_po) / gains.touchdown_time
    controller_phase = phase_po + timed_rate * jnp.clip(time, 0.0, gains.touchdown_time)
    timed = jnp.where(time < gains.touchdown_time, timed_rate, 0.0) + HIP_COUPLING * (
        controller_phase - stride_phase
    )
    return jnp.where(stance, waiting / period, jnp.maximum(timed, 0.0))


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
    with _mjx_promotion():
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
            value, slope, curvature = _lookup(table, stride_phase)
            return jnp.stack([value, slope * rate, curvature * rate * rate])

        hip, height = prescribed(trial.hip), prescribed(trial.pelvis_height)
        forward = prescribed(trial.pelvis_forward)
        forward = forward.at[:2].add(trial.stride_length * jnp.stack([phase, rate]))
        support = _lookup(trial.support, stride_phase)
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
        with _mjx_promotion():
            for _ in range(substeps):
                data = mjx.step(model, data)
        # The pelvis_z DOF is a world-vertical slide at the root: its constraint force is
        # the total vertical contact force (joint limits act on their own DOF only).
        grf = data.qfrc_constraint[PELVIS_Z]
        reference = _lookup(trial.reference, stride_phase)
        out = (start.qpos, start.qvel, jnp.stack([knee_cmd, ankle_cmd]), grf, cstate.state)
        next_carry = (data, cstate, strides, stride_phase + rate * period)
        return next_carry, out + (phase, reference)

    carry = (data, cstate, zero, zero)
    _, out = jax.lax.scan(tick, carry, None, length=trial.length)
    return LegTrajectory(*out)


def walking_controller(gains: WalkingGains, reference: ReferenceGait) -> WalkingController:
    """The controller with the reference stride's knee and ankle for its time-based states."""
    trajectory = np.stack([reference.knee, reference.ankle], axis=-1)
    return WalkingController(gains, jnp.asarray(trajectory))


def walking_loss(
    gains: WalkingGains,
    joints: LegJoints,
    reference: ReferenceGait,
    *,
    speed: float = 1.1,
    strides: float = 1.0,
    sample_period: float = 1e-3,
) -> Float[Array, ""]:
    """RMS knee-plus-ankle angle error [rad] of the simulated walk against the reference
    stride (both joints pooled), for tuning; differentiable w.r.t. `gains` and `joints` (see
    the module docstring on events). The prescribed hip motion depends only on `speed`
    (Table V timing), not on the gains being tuned."""
    trial = walking_trial(reference, speed=speed, strides=strides, sample_period=sample_period)
    return trial_loss(gains, joints, reference, trial)


def trial_loss(gains, joints, reference, trial: WalkingTrial) -> Float[Array, ""]:
    """`walking_loss` on a given `WalkingTrial`."""
    out = simulate_leg(joints, walking_controller(gains, reference), trial)
    error = out.qpos[:, [KNEE, ANKLE]] - out.reference
    return jnp.sqrt(jnp.mean(error * error))


def simulate_walking(
    speed: float = 1.1,
    strides: int = 10,
    *,
    joints: LegJoints | None = None,
    gains: WalkingGains | None = None,
    subject: str = "able-bodied",
    sample_period: float = 1e-3,
    reference: ReferenceGait | None = None,
    name: str = "walking",
):
    """A synthetic walking trial of the knee-ankle leg -> `diffsim.Recording`.

    Args:
        speed: walking speed [m/s], 0.9 to 1.6 (Table V).
        strides: about this many strides (nominal stride time `stride_period`).
        joints: knee and ankle joint models (default `elery_joints()`); give known friction
            and damping here to make identification data.
        gains: controller gains (default Table IV + Table V at `speed` for `subject`).
        sample_period: controller tick = MuJoCo step [s].
        reference: the reference stride (default the shipped one).

    Channels (SI): knee/ankle/hip .position [rad], pelvis_x/pelvis_z .position (the
    trolley's slides, MuJoCo qpos: forward and height less the leg length) [m] (with them
    the recording holds the whole MuJoCo state, for inverse dynamics), knee/ankle .velocity
    [rad/s],
    knee/ankle .torque (actuator, after saturation) [N m], grf (vertical) [N], phase (the
    hip's gait phase in [0, 1)) [1], controller.phase (controller state index into
    `STATES`) [1]. Raises `InputError` for a speed outside Table V and `SimulationError` if
    the simulation diverges.
    """
    from .._errors import InputError, SimulationError
    from .._recording import Channel, Recording, Trial
    from .._units import role_unit
    from ._reference_gait import ATTRIBUTION, load_reference_gait
    from ._walking_controller import STATES

    if strides <= 0:
        raise InputError(f"strides must be positive, got {strides}")
    reference = load_reference_gait() if reference is None else reference
    joints = elery_joints() if joints is None else joints
    gains = table_gains(speed, subject) if gains is None else gains
    trial = walking_trial(reference, speed=speed, strides=strides, sample_period=sample_period)
    # Forward only, so the contact is solved to convergence (see `leg_mjx_model`).
    model = leg_mjx_model(sample_period, iterations=CONVERGED_ITERATIONS)
    controller = walking_controller(gains, reference)
    out = jax.jit(functools.partial(simulate_leg, model=model))(joints, controller, trial)
    out = jax.tree.map(np.asarray, out)
    bad = ~np.all(np.isfinite(out.qpos), axis=-1)
    if bad.any():
        k = int(np.argmax(bad))
        raise SimulationError(f"walking simulation diverged at t = {k * sample_period:.3f} s")
    signals = {
        "knee.position": out.qpos[:, KNEE],
        "ankle.position": out.qpos[:, ANKLE],
        "hip.position": out.qpos[:, HIP],
        "pelvis_x.position": out.qpos[:, PELVIS_X],
        "pelvis_z.position": out.qpos[:, PELVIS_Z],
        "knee.velocity": out.qvel[:, KNEE],
        "ankle.velocity": out.qvel[:, ANKLE],
        "knee.torque": out.torque[:, 0],
        "ankle.torque": out.torque[:, 1],
        "grf": out.grf,
        "phase": np.mod(out.phase, 1.0),
        "controller.phase": out.state.astype(float),
    }
    channels = {
        k: Channel(v, role_unit(k, "prismatic" if k.startswith("pelvis") else "rotary"))
        for k, v in signals.items()
    }
    metadata = {
        "speed": speed,
        "subject": subject,
        "controller": {"kind": "walking_fsm", "states": list(STATES), **_plain(gains)},
        "joints": {"knee": _plain(joints.knee), "ankle": _plain(joints.ankle)},
        "reference": ATTRIBUTION,
        "timestep": sample_period,
    }
    time = np.arange(trial.length) * sample_period
    return Recording((Trial(name, "walking", "rotary", time, channels, metadata),))


def _plain(module) -> dict:
    """A module's array leaves as JSON-able floats / lists (nested modules flattened)."""
    import dataclasses

    values = {}
    for field in dataclasses.fields(module):
        value = getattr(module, field.name)
        if isinstance(value, eqx.Module):
            values.update(_plain(value))
        elif isinstance(value, str | int | tuple) and not hasattr(value, "shape"):
            values[field.name] = list(value) if isinstance(value, tuple) else value
        else:
            array = np.asarray(value, dtype=float)
            # JSON has no infinity: an inactive limit is written as null.
            values[field.name] = np.where(np.isfinite(array), array, np.nan).tolist()
            values[field.name] = _nan_to_none(values[field.name])
    return values


def _nan_to_none(value):
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return None if value != value else value
