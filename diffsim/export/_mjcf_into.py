"""The identified joint written into the user's own MuJoCo robot, edited with `mujoco.MjSpec`.

Only the named joint and its actuator change: the joint's `armature` (the identified inertia
minus what the robot already puts on that degree of freedom), `damping`, `frictionloss` (with
its constraint stiffened, `stiffen_friction`), and the actuator's gear and force limit.

The robot's own inertia about the joint is the diagonal of MuJoCo's joint-space inertia matrix
(`mj_fullM`) at `qpos0`, minus the joint's current armature. `qpos0` is the configuration the
robot file is written in; the bench pose of the identification is not known here. For a serial
chain that inertia depends on the downstream joints' angles, so it is also evaluated over
their ranges and a warning says how far it moves when that is more than a few per cent.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from .._errors import InputError
from ..documents.model import Model
from ._mjcf import DEFAULT_RATE, add_drive, stiffen_friction
from ._terms import Exported, friction_losses, joint_terms, scale_note

_KINDS = {mujoco.mjtJoint.mjJNT_HINGE: "rotary", mujoco.mjtJoint.mjJNT_SLIDE: "prismatic"}
_SPREAD_WARNING = 0.05  # relative change of the robot's own inertia worth a warning
_SPREAD_SAMPLES = 64


def load_robot(path: str | Path) -> mujoco.MjSpec:
    """Parse and compile a robot MJCF; `InputError` naming the file and MuJoCo's reason."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path=path)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        spec.compile()
    except ValueError as e:  # MuJoCo's parse and compile errors
        reason = " ".join(str(e).split())
        raise InputError(f"MuJoCo cannot load it: {reason}", path=path) from None
    return spec


def find_joint(spec: mujoco.MjSpec, name: str, kind: str, path) -> mujoco.MjsJoint:
    """The hinge or slide joint `name` of `kind`; `InputError` listing those present."""
    joint = spec.joint(name)
    present = [j.name for j in spec.joints if j.type in _KINDS and j.name]
    if joint is None or joint.type not in _KINDS:
        what = "no hinge or slide joint" if joint is None else "not a hinge or slide joint:"
        raise InputError(
            f"{what} {name!r}; its hinge and slide joints are: {', '.join(present) or 'none'}",
            path=path,
        )
    if _KINDS[joint.type] != kind:
        raise InputError(
            f"joint {name!r} is {_KINDS[joint.type]} but the model is a {kind} joint", path=path
        )
    return joint


def own_inertia(model: mujoco.MjModel, dof: int, qpos: np.ndarray) -> float:
    """What MuJoCo puts on `dof` besides the joint's armature at `qpos`: links (and actuator
    armature x gear^2) [kg m^2 or kg]."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return float(full[dof, dof] - model.dof_armature[dof])


def _inertia_range(model: mujoco.MjModel, joint_id: int, dof: int) -> tuple[float, float]:
    """Min and max of `own_inertia` over random configurations of the downstream joints."""
    body = model.jnt_bodyid[joint_id]
    downstream = [
        j
        for j in range(model.njnt)
        if int(model.jnt_type[j])
        in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        and j != joint_id
        and _descends(model, model.jnt_bodyid[j], body)
    ]
    if not downstream:
        value = own_inertia(model, dof, model.qpos0)
        return value, value
    rng = np.random.default_rng(0)
    values = []
    for _ in range(_SPREAD_SAMPLES):
        qpos = model.qpos0.copy()
        for j in downstream:
            low, high = model.jnt_range[j] if model.jnt_limited[j] else (-math.pi, math.pi)
            qpos[model.jnt_qposadr[j]] = rng.uniform(low, high)
        values.append(own_inertia(model, dof, qpos))
    return min(values), max(values)


def _descends(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = model.body_parentid[body]
    return False


def into_mjcf(
    model: Model, robot: str | Path, joint_name: str, *, sample_rate: float | None = None
) -> Exported:
    """The robot MJCF at `robot` with joint `joint_name` set to the identified joint.

    Args:
        model: the identified model.
        robot: the user's MJCF file (read, never written).
        joint_name: a hinge (rotary model) or slide (prismatic) joint of it.
        sample_rate: controller rate [Hz] a delay is counted in; default the model's, else 1 kHz.

    Raises:
        InputError: the robot cannot be loaded, or has no such joint of the model's kind.
    """
    spec = load_robot(robot)
    joint = find_joint(spec, joint_name, model.joint.kind, robot)
    compiled = spec.compile()
    joint_id = compiled.joint(joint_name).id
    dof = int(compiled.jnt_dofadr[joint_id])
    terms = joint_terms(model.joint)
    unit = "kg m^2" if terms.kind == "rotary" else "kg"
    own = own_inertia(compiled, dof, compiled.qpos0)
    notes = []
    low, high = _inertia_range(compiled, joint_id, dof)
    if high - low > _SPREAD_WARNING * terms.inertia:
        notes.append(
            f"the robot's own inertia about {joint_name!r} moves from {low:.6g} to {high:.6g} "
            f"{unit} with the downstream joints' angles; armature uses its value at qpos0, {own:.6g}"
        )
    armature = terms.inertia - own
    if armature < 0:
        notes.append(
            f"the robot's own inertia about {joint_name!r} at qpos0, {own:.6g} {unit}, exceeds the "
            f"identified {terms.inertia:.6g} {unit}: armature set to 0 (the robot's masses and "
            "the identification disagree)"
        )
    actuators = [
        a
        for a in spec.actuators
        if a.target == joint_name and a.trntype == mujoco.mjtTrn.mjTRN_JOINT
    ]
    # MuJoCo 4 actuators may carry their own damping, reflected by gear^2: keep the total.
    damping = terms.damping - sum(a.damping[0] * a.gear[0] ** 2 for a in actuators)
    if damping < 0:
        notes.append(
            f"the actuators on {joint_name!r} already damp it more than identified; joint "
            "damping set to 0"
        )
    joint.armature = max(armature, 0.0)
    joint.damping = [max(damping, 0.0), 0.0, 0.0]
    joint.frictionloss = terms.frictionloss
    stiffen_friction(joint, spec.option.timestep)
    notes += _set_actuator(spec, actuators, joint_name, model, terms, sample_rate)
    notes += _not_exported(model, terms, joint_name)
    lines = [
        f"diffsim export set joint {joint_name!r} to an identified model: armature = the "
        f"identified inertia {terms.inertia:.6g} {unit} minus the robot's own {own:.6g} at "
        "qpos0; damping, frictionloss (solref_friction 2 steps) and its actuator's gear and "
        "limit. Nothing else was changed.",
        *(f"NOT EXACT: {line}" for line in notes),
    ]
    text = "\n".join(line.replace("--", "- -") for line in lines)
    spec.comment = f"{spec.comment}\n{text}\n" if spec.comment else f"\n{text}\n"
    spec.compile()
    return Exported(spec.to_xml(), tuple(notes))


def _set_actuator(spec, actuators, joint_name, model, terms, sample_rate) -> list[str]:
    notes = []
    rate = sample_rate or model.sample_rate or DEFAULT_RATE
    if not actuators:
        actuator = spec.add_actuator(name=f"{joint_name}_motor", target=joint_name)
        actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
        notes.append(f"no actuator drove {joint_name!r}: added motor {actuator.name!r}")
    else:
        actuator = actuators[0]
        if len(actuators) > 1:
            notes.append(
                f"{len(actuators)} actuators drive {joint_name!r}; only {actuator.name!r} got the "
                "identified gear and limit"
            )
    if "gear_ratio" not in model.document.get("parameters", {}):
        # No identified transmission: keep the robot's gear, its limit in its own units.
        terms = _with_gear(terms, float(actuator.gear[0]))
    add_drive(spec, actuator, terms, rate, spec.option.timestep)
    return notes


def _with_gear(terms, gear: float):
    import dataclasses

    return dataclasses.replace(terms, gear_ratio=abs(gear) or 1.0)


def _not_exported(model: Model, terms, joint_name) -> list[str]:
    lines = friction_losses(model.joint, "MuJoCo")
    unit = "N m" if terms.kind == "rotary" else "N"
    if terms.gravity:
        lines.append(
            f"identified gravity {terms.gravity:.6g} {unit} not written: the robot's own masses "
            "give its gravity torque"
        )
    if terms.offset:
        lines.append(
            f"identified constant bias (offset) {terms.offset:.6g} {unit} not written into the "
            "robot; the standalone export applies it as an always-on actuator"
        )
    if math.isfinite(terms.lower_limit) or math.isfinite(terms.upper_limit):
        lines.append(f"identified hard stops not written: {joint_name!r} keeps the robot's range")
    return lines + scale_note(model.document)
