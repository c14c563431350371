"""The one mapping from a model file's joint to the walking leg's knee (simulate and tune both
walk this knee, so the same MODEL.json walks the same knee).

The leg's knee is Elery et al.'s drive on MuJoCo's shank and foot: the links carry the
inertia and gravity, so a model file of the free-swinging knee (inertia: links + drive)
describes the same joint. What the file sets at the knee: every parameter it names except
the link's (`LINK_PARAMETERS`), and its friction model. Refused, naming the parameter: a
prismatic joint (the knee is rotary), LuGre friction (the leg models friction by its steady
state), a drive delay (the leg does not model one).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

from .._errors import InputError
from .._joint import Joint, replace
from ._simulate_walking import LegJoints, elery_joints

LINK_PARAMETERS = ("inertia", "gravity", "gravity_angle")  # MuJoCo's links carry these


def knee_joints(joint: Joint, names: Iterable[str], *, path=None) -> LegJoints:
    """Elery's leg with `joint`'s parameters `names` (less the link's) and friction model at
    the knee; Elery's ankle. `InputError` for prismatic, LuGre or a drive delay."""
    from ..documents.model import joint_parameters

    if joint.kind != "rotary":
        raise InputError(
            "parameter 'joint': the walking leg's knee is rotary; the model is prismatic",
            path=path,
        )
    if joint.friction == "lugre":
        raise InputError(
            "parameter 'friction': the walking leg models friction by its steady state: use "
            "viscous, coulomb or stribeck, not lugre",
            path=path,
        )
    if joint.drive.delay:
        raise InputError(
            "parameter 'delay': the walking leg does not model a drive delay", path=path
        )
    keep = [n for n in names if n not in LINK_PARAMETERS]
    joints = elery_joints()
    knee = replace(joints.knee, **joint_parameters(joint, keep))
    knee = dataclasses.replace(knee, friction=joint.friction)
    return dataclasses.replace(joints, knee=knee)
