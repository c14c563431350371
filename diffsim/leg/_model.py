"""The knee-ankle leg: a planar MJCF model with Winter's anthropometrics for a 75 kg person.

Sagittal plane x (forward) - z (up). A pelvis "trolley" slides forward (`pelvis_x`) and up
(`pelvis_z`); the thigh hangs from it at the hip; shank and foot follow through the knee and
the ankle. The foot touches the ground with a heel and a toe sphere. Angles (all hinges):

- hip: thigh angle from the vertical, flexion (thigh forward) positive [rad];
- knee: flexion positive, 0 = straight [rad];
- ankle: dorsiflexion (toes up) positive, 0 = foot perpendicular to the shank [rad].

Segment parameters (Winter, "Biomechanics and Motor Control of Human Movement", Table 4.1;
body mass M = 75 kg, height H = 1.75 m):

| segment | mass / M | length / H | COM / length (from proximal) | radius of gyration / length |
|---|---|---|---|---|
| thigh | 0.100 | 0.245 | 0.433 | 0.323 |
| shank | 0.0465 | 0.246 | 0.433 | 0.302 |
| foot | 0.0145 | 0.152 (length), 0.039 (ankle height) | 0.50 | 0.475 |

which gives thigh 7.50 kg, 0.429 m, I = 0.144 kg m^2; shank 3.49 kg, 0.431 m, I = 0.0589
kg m^2; foot 1.09 kg, 0.266 m long, I = 0.0174 kg m^2 (about each COM, sagittal axis). The
rest of the body (62.9 kg) rides on the trolley, so the vertical slide carries 75 kg.

The hip is never free: `pelvis_x` and `hip` get a large armature and are driven along the
reference by a feed-forward plus stiff PD force (`diffsim.leg._simulate_leg`), so the
leg's reaction barely disturbs them; `pelvis_z` is free (the body's weight is real).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

BODY_MASS = 75.0  # kg
BODY_HEIGHT = 1.75  # m
GRAVITY = 9.81  # m/s^2

# qpos / qvel indices (every joint has one DOF).
PELVIS_X, PELVIS_Z, HIP, KNEE, ANKLE = range(5)
LEG_JOINTS = (KNEE, ANKLE)

# Armature of the prescribed DOFs: heavy enough that the leg's reaction is ~1 % of the
# driving force, light enough to keep the mass matrix well conditioned in float32.
PRESCRIBED_ARMATURE = {"pelvis_x": 1000.0, "hip": 100.0}  # kg, kg m^2


@dataclasses.dataclass(frozen=True)
class Segment:
    """A rigid link: mass [kg], length [m], COM distance from the proximal joint [m], sagittal
    moment of inertia about the COM [kg m^2]."""

    mass: float
    length: float
    com: float
    inertia: float


def _winter(mass_fraction, length_fraction, com_fraction, gyration_fraction, *, length=None):
    length = BODY_HEIGHT * length_fraction if length is None else length
    mass = BODY_MASS * mass_fraction
    return Segment(mass, length, com_fraction * length, mass * (gyration_fraction * length) ** 2)


THIGH = _winter(0.100, 0.245, 0.433, 0.323)
SHANK = _winter(0.0465, 0.246, 0.433, 0.302)
FOOT = _winter(0.0145, 0.152, 0.50, 0.475)
ANKLE_HEIGHT = 0.039 * BODY_HEIGHT  # ankle axis above the sole [m]
HEEL = -0.25 * FOOT.length  # heel behind the ankle axis [m]
TOE = 0.75 * FOOT.length  # toe (metatarsal heads) ahead of it [m]
CONTACT_RADIUS = 0.02  # heel and toe spheres [m]
TRUNK_MASS = BODY_MASS - THIGH.mass - SHANK.mass - FOOT.mass

# Joint ranges (Elery et al.'s prosthesis): knee 0 to 105 deg, ankle -28 to 20 deg.
KNEE_RANGE = (0.0, np.deg2rad(105.0))
ANKLE_RANGE = (np.deg2rad(-28.0), np.deg2rad(20.0))


def leg_length() -> float:
    """Hip to sole with the knee straight and the foot flat [m]."""
    return THIGH.length + SHANK.length + ANKLE_HEIGHT


def leg_mjcf(
    *,
    timestep: float = 1e-3,
    friction: float = 1.0,
    hip_height: float | None = None,
    iterations: int = 1,
    ls_iterations: int = 8,
):
    """The MJCF text of the leg.

    Args:
        timestep: MuJoCo step [s] (semi-implicit Euler, implicit joint damping).
        friction: heel/toe - ground sliding friction coefficient [1].
        iterations, ls_iterations: constraint solver (Newton) iterations and line-search
            iterations. One warm-started Newton iteration per step is what makes MJX
            reverse-differentiable (more than one runs a `while_loop`, which has no reverse
            mode), but it does not converge the friction cone: at heel strike the heel slid
            2-4 cm that a converged solve (4 iterations; 8 give the same strides) holds to
            under 1 cm, and heel/toe chatter spiked the GRF to 10-15 kN. Walking trials use
            the converged solve (`diffsim.leg.simulate_walking`); gradients the single one.
        hip_height: initial hip height [m]; by default the straight leg just touching.
    """
    hip_height = leg_length() if hip_height is None else hip_height
    sole = -(ANKLE_HEIGHT - CONTACT_RADIUS)  # sphere centres below the ankle axis
    foot_com_x = HEEL + 0.5 * FOOT.length

    def inertial(pos, seg):
        # Sagittal inertia about y; the others only need to be positive (planar model).
        i = seg.inertia
        return (
            f'<inertial pos="{pos}" mass="{seg.mass:.6g}" '
            f'diaginertia="{i:.6g} {i:.6g} {0.1 * i:.6g}"/>'
        )

    return f"""
<mujoco model="knee_ankle_leg">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" gravity="0 0 {-GRAVITY}" integrator="Euler" cone="pyramidal"
    iterations="{iterations}" ls_iterations="{ls_iterations}"/>
  <default><geom contype="1" conaffinity="1" condim="3" friction="{friction} 0.005 0.0001"
    solref="0.01 1" solimp="0.95 0.99 0.001"/></default>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 1"/>
    <body name="pelvis" pos="0 0 {hip_height}">
      <joint name="pelvis_x" type="slide" axis="1 0 0" armature="{PRESCRIBED_ARMATURE["pelvis_x"]}"/>
      <joint name="pelvis_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{TRUNK_MASS:.6g}" diaginertia="1 1 1"/>
      <body name="thigh">
        <joint name="hip" type="hinge" axis="0 -1 0" armature="{PRESCRIBED_ARMATURE["hip"]}"/>
        {inertial(f"0 0 {-THIGH.com:.6g}", THIGH)}
        <body name="shank" pos="0 0 {-THIGH.length:.6g}">
          <joint name="knee" type="hinge" axis="0 1 0" range="{KNEE_RANGE[0]} {KNEE_RANGE[1]:.6g}"/>
          {inertial(f"0 0 {-SHANK.com:.6g}", SHANK)}
          <body name="foot" pos="0 0 {-SHANK.length:.6g}">
            <joint name="ankle" type="hinge" axis="0 -1 0" range="{ANKLE_RANGE[0]:.6g} {ANKLE_RANGE[1]:.6g}"/>
            {inertial(f"{foot_com_x:.6g} 0 {-0.5 * ANKLE_HEIGHT:.6g}", FOOT)}
            <geom name="heel" type="sphere" size="{CONTACT_RADIUS}" pos="{HEEL:.6g} 0 {sole:.6g}"/>
            <geom name="toe" type="sphere" size="{CONTACT_RADIUS}" pos="{TOE:.6g} 0 {sole:.6g}"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def leg_model(**options) -> mujoco.MjModel:
    """The compiled MuJoCo model (`leg_mjcf` options)."""
    return mujoco.MjModel.from_xml_string(leg_mjcf(**options))


def sole_points(hip, knee, ankle) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: (heel, toe) sole points relative to the hip, each [..., 2] (x, z)
    [m], from hip, knee, ankle angles [rad] (this module's conventions)."""
    hip, knee, ankle = (np.asarray(a) for a in (hip, knee, ankle))
    shank = hip - knee  # shank angle from the vertical, forward positive
    knee_x, knee_z = THIGH.length * np.sin(hip), -THIGH.length * np.cos(hip)
    ankle_x = knee_x + SHANK.length * np.sin(shank)
    ankle_z = knee_z - SHANK.length * np.cos(shank)
    foot = -shank - ankle  # foot pitch, toe-down positive: 0 = flat with a vertical shank

    def point(along, below):
        x = ankle_x + along * np.cos(foot) - below * np.sin(foot)
        z = ankle_z - along * np.sin(foot) - below * np.cos(foot)
        return np.stack([x, z], axis=-1)

    return point(HEEL, ANKLE_HEIGHT), point(TOE, ANKLE_HEIGHT)
