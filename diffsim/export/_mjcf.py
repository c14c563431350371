"""The identified joint as a standalone MuJoCo model (MJCF), built with `mujoco.MjSpec`.

    <option timestep="T/substeps" integrator="implicitfast"/>
    <body name="link">  a point mass whose m g l and angle give the fitted gravity torque
      <joint armature="the rest of the inertia" damping="viscous" frictionloss="Coulomb"/>
    <general gear="n" ctrlrange="torque limit / n"/>  a motor: ctrl is the motor-side torque
    <general name="offset" biasprm="-offset"/>        the constant bias, when fitted

Why the body carries only a tenth of the inertia: only m l (the gravity torque) and the
inertia are identified, not m and l apart; any split reproduces the joint. With the body's
share small and fixed, `armature` holds the rest, so a randomised armature (`--ranges`)
varies the inertia without moving the gravity torque, and stays positive across the range.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ..documents.model import Model
from ._terms import GRAVITY, Exported, JointTerms, friction_losses, joint_terms, scale_note

# The link body's share of the identified inertia (the rest is armature), and of that the
# share about its own centre of mass (MuJoCo needs a positive body inertia).
BODY_SHARE = 0.1
_COM_SHARE = 0.01
DEFAULT_RATE = 1000.0  # [Hz] `diffsim simulate`'s default controller rate
HINGE_AXIS = (0.0, 1.0, 0.0)  # gravity -z: a hinge about y swings in the x-z plane
SLIDE_AXIS = (1.0, 0.0, 0.0)  # horizontal: the world's gravity does no work along it


def timestep_for(rate: float, substeps: int) -> float:
    """MuJoCo's step [s]: diffsim's plant substep T / substeps, the command held a tick."""
    return 1.0 / (rate * substeps)


def add_drive(spec: mujoco.MjSpec, actuator, terms: JointTerms, rate: float, timestep: float):
    """Make `actuator` the joint's drive: a motor with gear n, its limit and its delay.

    MuJoCo clamps the actuator force (before the gear) to `forcerange`, so the joint-side
    limit L becomes L / n there and in `ctrlrange`: ctrl is the motor-side torque.
    """
    n = terms.gear_ratio
    actuator.gear = [n, 0, 0, 0, 0, 0]
    if math.isfinite(terms.torque_limit):
        limit = terms.torque_limit / n
        actuator.ctrlrange = [-limit, limit]
        actuator.forcerange = [-limit, limit]
        actuator.ctrllimited = actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    if terms.delay:
        # diffsim delays the command by whole controller ticks; MuJoCo reads the held ctrl
        # from a history buffer of one sample per step, `delay` seconds back.
        actuator.delay = terms.delay / rate
        actuator.nsample = int(round(terms.delay / (rate * timestep))) + 1


def add_offset(spec: mujoco.MjSpec, target: str, offset: float) -> None:
    """The constant bias torque as an always-on actuator: force = biasprm[0] = -offset."""
    actuator = spec.add_actuator(name=f"{target}_offset", target=target)
    actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
    actuator.gainprm[0] = 0.0
    actuator.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    actuator.biasprm[0] = -offset
    actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE


def stiffen_friction(joint, timestep: float) -> None:
    """Make `frictionloss` as rigid as MuJoCo allows: time constant 2 steps, critical damping.

    MuJoCo's dry friction is a soft constraint with a 0.02 s time constant by default; on the
    shipped free swing that alone moved the trajectory 0.0147 rad RMS away from exact Coulomb
    friction (diffsim), 4e-5 rad at 2 steps (benchmarks/RESULTS.md, "Export to MuJoCo").
    """
    joint.solref_friction = [2 * timestep, 1.0]


def set_stops(joint, terms: JointTerms) -> list[str]:
    """Hard stops as a joint range whose constraint has the stops' stiffness and damping."""
    if not (math.isfinite(terms.lower_limit) or math.isfinite(terms.upper_limit)):
        return []
    big = 1e10  # MuJoCo ranges are two-sided; an open side lies beyond any motion
    lower = terms.lower_limit if math.isfinite(terms.lower_limit) else -big
    upper = terms.upper_limit if math.isfinite(terms.upper_limit) else big
    joint.range = [lower, upper]
    joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    if terms.stop_stiffness > 0:
        # Negative solref: the limit constraint's own stiffness and damping, which MuJoCo takes
        # per unit of the joint's inertia (an acceleration per rad), hence / J.
        joint.solref_limit = [
            -terms.stop_stiffness / terms.inertia,
            -terms.stop_damping / terms.inertia,
        ]
    return [
        f"hard stops [{lower:.6g}, {upper:.6g}]: a MuJoCo joint limit, a soft constraint with "
        f"the stops' stiffness {terms.stop_stiffness:.6g} and damping {terms.stop_damping:.6g} "
        "(solref / inertia), not diffsim's explicit spring-damper: same penetration to 2 %, "
        "trajectories apart by ~10 % of the motion after a few impacts"
    ]


def pendulum(terms: JointTerms) -> tuple[float, float]:
    """(mass [kg], length [m]) of the link's point mass: m l^2 = (1 - COM share) of the
    body's share of the inertia, m g l = |gravity| (rotary, gravity != 0)."""
    length = (1 - _COM_SHARE) * BODY_SHARE * terms.inertia * GRAVITY / abs(terms.gravity)
    return abs(terms.gravity) / (GRAVITY * length), length


def _add_link(spec: mujoco.MjSpec, terms: JointTerms) -> tuple[object, list[str]]:
    body = spec.worldbody.add_body(name="link")
    body.explicitinertial = True
    body.ipos = [0.0, 0.0, 0.0]  # unset (NaN) ipos would leave the inertial out of to_xml()
    share = BODY_SHARE * terms.inertia
    lost = []
    if terms.kind == "prismatic":
        body.mass = share
        body.inertia = [share] * 3  # [kg m^2]: no rotation about a slide, any value is exact
        if terms.gravity != 0:
            lost.append(
                f"gravity {terms.gravity:.6g} N sin(q - {terms.gravity_angle:.6g}) on a prismatic "
                "joint has no MuJoCo counterpart (a slide's weight is constant); left out"
            )
    elif terms.gravity == 0:
        body.mass = 1.0  # on the axis its weight exerts no torque: any mass is exact
        body.inertia = [share] * 3
    else:
        # Hanging at q = gravity_angle: diffsim's -gravity sin(q - gravity_angle).
        body.mass, length = pendulum(terms)
        angle = terms.gravity_angle
        direction = np.sign(terms.gravity) * np.array([math.sin(angle), 0.0, -math.cos(angle)])
        body.ipos = length * direction
        body.inertia = [_COM_SHARE * share] * 3
    return body, lost


def joint_mjcf(
    model: Model, *, sample_rate: float | None = None, substeps: int = 10, name: str = "joint"
):
    """A standalone MJCF of the identified joint.

    Args:
        model: the identified model (`diffsim.load_model`).
        sample_rate: controller rate [Hz] the timestep derives from; default the model's
            controller rate, else 1 kHz.
        substeps: MuJoCo steps per controller tick (diffsim's plant substeps).
        name: the joint's name; the actuator is `{name}_motor`.

    Returns:
        `Exported`: the XML text and one warning per term MuJoCo cannot hold.
    """
    terms = joint_terms(model.joint)
    rate = sample_rate or model.sample_rate or DEFAULT_RATE
    timestep = timestep_for(rate, substeps)
    spec = mujoco.MjSpec()
    spec.modelname = "diffsim_joint"
    spec.compiler.autolimits = True
    spec.compiler.degree = False  # ranges in rad, as diffsim (an MjSpec defaults to degrees)
    spec.option.timestep = timestep
    spec.option.gravity = [0.0, 0.0, -GRAVITY]
    # implicitfast: backward Euler in the joint damping, as diffsim's integrator is, so a
    # stiff viscous term (EMPS: b h / m) is as stable in MuJoCo as in diffsim.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    body, lost = _add_link(spec, terms)
    kind = mujoco.mjtJoint.mjJNT_HINGE if terms.kind == "rotary" else mujoco.mjtJoint.mjJNT_SLIDE
    joint = body.add_joint(name=name, type=kind)
    joint.axis = HINGE_AXIS if terms.kind == "rotary" else SLIDE_AXIS
    joint.armature = (1 - BODY_SHARE) * terms.inertia
    joint.damping = [terms.damping, 0.0, 0.0]  # MuJoCo 4: linear, quadratic, cubic
    joint.frictionloss = terms.frictionloss
    stiffen_friction(joint, timestep)
    lost += set_stops(joint, terms)
    lost += friction_losses(model.joint, "MuJoCo") + scale_note(model.document)
    motor = spec.add_actuator(name=f"{name}_motor", target=name)
    motor.trntype = mujoco.mjtTrn.mjTRN_JOINT
    add_drive(spec, motor, terms, rate, timestep)
    if terms.offset != 0:
        add_offset(spec, name, terms.offset)
    spec.comment = _comment(terms, rate, substeps, timestep, lost)
    spec.compile()  # refuse to write a model MuJoCo itself would not load
    return Exported(spec.to_xml(), tuple(lost))


def _comment(terms: JointTerms, rate, substeps, timestep, lost) -> str:
    unit = "N m" if terms.kind == "rotary" else "N"
    lines = [
        "Exported by diffsim export from an identified joint model (SI units, joint side).",
        f"timestep {timestep:.6g} s = 1 / ({rate:.6g} Hz x {substeps}): diffsim's plant substep;",
        "  hold ctrl for one controller tick (that many steps), as diffsim's zero-order hold does.",
        "integrator implicitfast: the joint damping is integrated implicitly, as in diffsim.",
        f"ctrl is the motor-side torque [{unit}]: the joint receives gear x ctrl.",
        "frictionloss is MuJoCo's soft friction constraint (solref_friction: time constant",
        "  2 steps, the stiffest MuJoCo advises): a joint loaded below it still creeps slowly",
        "  where diffsim's exact Coulomb friction holds it still.",
    ]
    if terms.offset:
        lines.append(
            f"actuator *_offset applies the fitted constant bias -({terms.offset:.6g}) {unit}."
        )
    lines += [f"NOT EXACT: {line}" for line in lost]
    # An XML comment may not hold "--".
    return "\n" + "\n".join(line.replace("--", "- -") for line in lines) + "\n"
