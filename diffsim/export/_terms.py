"""What a simulator's joint can hold of an identified `Joint`, and what it cannot.

MuJoCo and URDF describe a joint by one inertia (MuJoCo: the links' own plus `armature`), one
viscous `damping`, one dry-friction level (`frictionloss`, URDF `friction`) and a torque limit.
diffsim's drive terms reflect into those exactly (inertia by n^2, viscous by n^2, Coulomb by
n: `Joint.total_inertia`, `total_damping`, `reflected_coulomb`); the rest (Stribeck's breakaway
above Coulomb, LuGre's bristles, cogging, ...) has no such home, and each format says so in
one line per term, naming the nearest setting it used instead.
"""

from __future__ import annotations

import dataclasses
import math

from .._joint import Joint

# Standard gravity [m/s^2]: MuJoCo's default `option/gravity` (0 0 -9.81).
GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class Exported:
    """An exported file's text and one warning per identified term it cannot hold."""

    text: str
    warnings: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class JointTerms:
    """An identified joint as one-level simulator terms, joint side, SI units.

    Attributes:
        kind: "rotary" or "prismatic".
        inertia: total inertia, link plus reflected motor [kg m^2 or kg].
        damping: total viscous friction [N m s/rad or N s/m].
        frictionloss: total Coulomb friction [N m or N].
        gear_ratio: the drive's n [1].
        torque_limit: joint-side saturation [N m or N]; inf when none.
        gravity: m g l [N m] and gravity_angle [rad] (rotary).
        offset: constant bias torque [N m or N].
        lower_limit, upper_limit: hard stops [rad or m], +-inf when none.
        stop_stiffness, stop_damping: the stops' spring and damper.
        delay: input delay [controller samples].
    """

    kind: str
    inertia: float
    damping: float
    frictionloss: float
    gear_ratio: float
    torque_limit: float
    gravity: float
    gravity_angle: float
    offset: float
    lower_limit: float
    upper_limit: float
    stop_stiffness: float
    stop_damping: float
    delay: int


def joint_terms(joint: Joint) -> JointTerms:
    """The one-level terms of `joint` (drive terms reflected to the joint side)."""
    on = set(joint.terms)
    stops = joint.stops
    return JointTerms(
        kind=joint.kind,
        inertia=float(joint.total_inertia),
        damping=float(joint.total_damping),
        frictionloss=float(joint.coulomb + joint.reflected_coulomb),
        gear_ratio=float(joint.drive.gear_ratio),
        torque_limit=float(joint.drive.torque_limit),
        gravity=float(joint.gravity) if "gravity" in on else 0.0,
        gravity_angle=float(joint.gravity_angle),
        offset=float(joint.offset),
        lower_limit=float(stops.lower_limit) if "stops" in on else -math.inf,
        upper_limit=float(stops.upper_limit) if "stops" in on else math.inf,
        stop_stiffness=float(stops.stop_stiffness),
        stop_damping=float(stops.stop_damping),
        delay=int(joint.drive.delay),
    )


def friction_losses(joint: Joint, fmt: str) -> list[str]:
    """One line per friction or drive term that `fmt` ("MuJoCo", "URDF") cannot hold, with
    the nearest setting used; empty when the joint is viscous plus Coulomb."""
    lines = []
    unit = "N m" if joint.kind == "rotary" else "N"
    speed = "rad/s" if joint.kind == "rotary" else "m/s"
    level = "frictionloss" if fmt == "MuJoCo" else "friction"
    coulomb = float(joint.coulomb + joint.reflected_coulomb)
    if joint.friction in ("stribeck", "lugre") and float(joint.static) > float(joint.coulomb):
        lines.append(
            f"static friction {float(joint.static):.6g} {unit} above Coulomb "
            f"{float(joint.coulomb):.6g} {unit} (Stribeck velocity "
            f"{float(joint.stribeck_velocity):.6g} {speed}): {fmt} holds one dry-friction level; "
            f"{level} = the sliding (Coulomb) level {coulomb:.6g} {unit}, so breakaway is "
            "lower than identified"
        )
    if joint.friction == "lugre":
        lines.append(
            f"LuGre bristles (stiffness {float(joint.bristle_stiffness):.6g}, damping "
            f"{float(joint.bristle_damping):.6g}): {fmt} has no presliding state; left out "
            "(the joint sticks rigidly instead of through the bristle spring)"
        )
    if "cogging" in joint.terms and float(joint.drive.cogging_amplitude) != 0:
        lines.append(
            f"cogging ({float(joint.drive.cogging_amplitude):.6g} N m at the motor, "
            f"{float(joint.drive.cogging_periods):.6g} periods a motor revolution): {fmt} has no "
            "position-periodic joint torque; left out (its mean, zero, is used)"
        )
    return lines


def scale_note(document) -> list[str]:
    """A line when the fit fixed the inertia (no trial applied a torque): the torque scale of
    every exported parameter is then relative, not absolute."""
    if document.get("parameters", {}).get("inertia", {}).get("fixed"):
        return [
            "inertia was fixed in the fit, not identified: every torque parameter written is "
            "relative to it (its ratio to the inertia is what the data determined)"
        ]
    return []
