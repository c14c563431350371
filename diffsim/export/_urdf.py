"""The identified joint as URDF: `<dynamics damping friction>` and `<limit effort>`.

Standalone, a base link and one moving link whose inertial gives the fitted gravity torque;
`--into`, the user's URDF with only that joint's `dynamics` and `limit effort` set (read and
written with the standard library's `xml.etree`, comments kept, every other element as it
was). URDF has no armature, gear or actuator: the standalone link carries the whole inertia,
reflected motor terms included; into a robot, the inertia is the robot's own (a warning says
what the identification found).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from .._errors import InputError
from ..documents.model import Model
from ._mjcf import HINGE_AXIS, SLIDE_AXIS
from ._terms import GRAVITY, Exported, JointTerms, friction_losses, joint_terms, scale_note

_COM_SHARE = 0.01  # the link's inertia about its centre of mass, a share of the whole
_OPEN = 1e10  # a limit value that no motion reaches (URDF needs finite numbers)


def _g(value: float) -> str:
    return repr(float(value))


def _losses(model: Model, terms: JointTerms, *, into: bool) -> list[str]:
    unit = "N m" if terms.kind == "rotary" else "N"
    lines = friction_losses(model.joint, "URDF")
    if terms.delay:
        lines.append(f"input delay of {terms.delay} controller samples: URDF has none; left out")
    if terms.offset:
        lines.append(f"constant bias (offset) {terms.offset:.6g} {unit}: URDF has none; left out")
    if terms.gear_ratio != 1:
        lines.append(
            f"gear ratio {terms.gear_ratio:.6g}: URDF has no transmission; damping, friction, "
            "inertia and effort are written at the joint side"
        )
    if into:
        unit_i = "kg m^2" if terms.kind == "rotary" else "kg"
        lines.append(
            f"identified inertia {terms.inertia:.6g} {unit_i} (links and reflected motor) not "
            "written: URDF has no armature; the robot's links keep their own inertials"
        )
        if terms.gravity:
            lines.append(f"identified gravity {terms.gravity:.6g} {unit} not written: the "
                         "robot's own masses give its gravity torque")  # fmt: skip
    elif terms.kind == "prismatic" and terms.gravity:
        lines.append("gravity on a prismatic joint as sin(q - angle) has no URDF form; left out")
    return lines + scale_note(model.document)


def _set_dynamics(joint: ET.Element, terms: JointTerms) -> None:
    dynamics = joint.find("dynamics")
    if dynamics is None:
        dynamics = ET.SubElement(joint, "dynamics")
    dynamics.set("damping", _g(terms.damping))
    dynamics.set("friction", _g(terms.frictionloss))
    if math.isfinite(terms.torque_limit):
        limit = joint.find("limit")
        if limit is None:
            # URDF's <limit> needs a velocity; none was identified, so none that binds.
            limit = ET.SubElement(joint, "limit", {"velocity": _g(_OPEN)})
        limit.set("effort", _g(terms.torque_limit))


def _link(terms: JointTerms) -> ET.Element:
    link = ET.Element("link", {"name": "link"})
    inertial = ET.SubElement(link, "inertial")
    total = terms.inertia
    xyz = (0.0, 0.0, 0.0)
    if terms.kind == "prismatic":
        mass, com = total, total  # no rotation about a slide: any rotational inertia is exact
    elif terms.gravity == 0:
        mass, com = 1.0, total  # centre of mass on the axis: its weight exerts no torque
    else:
        length = (1 - _COM_SHARE) * total * GRAVITY / abs(terms.gravity)
        mass, com = abs(terms.gravity) / (GRAVITY * length), _COM_SHARE * total
        a, s = terms.gravity_angle, math.copysign(length, terms.gravity)
        xyz = (s * math.sin(a), 0.0, -s * math.cos(a))
    ET.SubElement(inertial, "origin", {"xyz": " ".join(map(_g, xyz)), "rpy": "0 0 0"})
    ET.SubElement(inertial, "mass", {"value": _g(mass)})
    ET.SubElement(inertial, "inertia", {k: _g(com) for k in ("ixx", "iyy", "izz")}
                  | {k: "0" for k in ("ixy", "ixz", "iyz")})  # fmt: skip
    return link


def joint_urdf(model: Model, *, name: str = "joint") -> Exported:
    """A standalone URDF of the identified joint: a fixed base and one moving link.

    The link hangs at `gravity_angle` with m g l = gravity (URDF's gravity is -z) and carries
    the whole inertia about the axis, a point mass plus 1 % about its centre of mass.
    """
    terms = joint_terms(model.joint)
    lost = _losses(model, terms, into=False)
    robot = ET.Element("robot", {"name": "diffsim_joint"})
    robot.append(ET.Comment(_comment(lost)))
    ET.SubElement(robot, "link", {"name": "base"})
    robot.append(_link(terms))
    stops = math.isfinite(terms.lower_limit) or math.isfinite(terms.upper_limit)
    kind = "prismatic" if terms.kind == "prismatic" else ("revolute" if stops else "continuous")
    joint = ET.SubElement(robot, "joint", {"name": name, "type": kind})
    ET.SubElement(joint, "parent", {"link": "base"})
    ET.SubElement(joint, "child", {"link": "link"})
    axis = HINGE_AXIS if terms.kind == "rotary" else SLIDE_AXIS
    ET.SubElement(joint, "axis", {"xyz": " ".join(map(_g, axis))})
    if kind != "continuous":
        effort = terms.torque_limit if math.isfinite(terms.torque_limit) else _OPEN
        ET.SubElement(joint, "limit", {
            "lower": _g(max(terms.lower_limit, -_OPEN)), "upper": _g(min(terms.upper_limit, _OPEN)),
            "effort": _g(effort), "velocity": _g(_OPEN)})  # fmt: skip
    _set_dynamics(joint, terms)
    ET.indent(robot)
    return Exported(ET.tostring(robot, encoding="unicode") + "\n", tuple(lost))


def into_urdf(model: Model, robot: str | Path, joint_name: str) -> Exported:
    """The URDF at `robot` with joint `joint_name`'s dynamics and effort limit identified.

    Raises:
        InputError: the file is not URDF, or has no such joint (the message lists them).
    """
    path = Path(robot)
    if not path.is_file():
        raise InputError("no such file", path=path)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    try:
        tree = ET.parse(path, parser)
    except ET.ParseError as e:
        raise InputError(f"not valid XML ({e})", path=path) from None
    root = tree.getroot()
    if root.tag != "robot":
        raise InputError(f"not a URDF: the root element is <{root.tag}>, not <robot>", path=path)
    joints = {j.get("name"): j for j in root.iter("joint")}
    moving = {"revolute": "rotary", "continuous": "rotary", "prismatic": "prismatic"}
    joint = joints.get(joint_name)
    if joint is None or joint.get("type") not in moving:
        names = [n for n, j in joints.items() if j.get("type") in moving]
        raise InputError(
            f"no revolute, continuous or prismatic joint {joint_name!r}; those present are: "
            f"{', '.join(names) or 'none'}",
            path=path,
        )
    if moving[joint.get("type")] != model.joint.kind:
        raise InputError(
            f"joint {joint_name!r} is {joint.get('type')} but the model is a {model.joint.kind} "
            "joint",
            path=path,
        )
    terms = joint_terms(model.joint)
    _set_dynamics(joint, terms)
    declaration = '<?xml version="1.0"?>\n' if path.read_text().lstrip().startswith("<?xml") else ""
    return Exported(
        declaration + ET.tostring(root, encoding="unicode") + "\n",
        tuple(_losses(model, terms, into=True)),
    )


def _comment(lost) -> str:
    lines = ["Exported by diffsim export from an identified joint model (SI units, joint side)."]
    lines += [f"NOT EXACT: {line}" for line in lost]
    return " " + "\n  ".join(line.replace("--", "- -") for line in lines) + " "
