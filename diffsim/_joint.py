"""Joint parameters: an immutable pytree of physical quantities at the joint side, SI units.

Rotary joints use rad and N m, prismatic joints m and N; the maths is shared. Which friction
model is on is static structure (`friction`), so changing it recompiles; every value is an
array leaf, so `vmap` over parameter sets and `grad` with respect to any of them just work.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

FRICTIONS = ("viscous", "coulomb", "stribeck", "lugre")
# Position-dependent terms that can be switched off statically: a sine per substep each.
TERMS = ("gravity", "cogging", "stops")
JOINT_KINDS = ("rotary", "prismatic")

Scalar = Float[Array, ""]


def _leaf(default: float):
    return eqx.field(default=default, converter=jnp.asarray)


class Drive(eqx.Module):
    """The motor and transmission behind the joint.

    Motor-side terms are reflected to the joint through the gear ratio n: inertia by n^2,
    viscous friction by n^2, Coulomb friction and cogging by n (Elery eq. for tau_j).

    Attributes:
        gear_ratio: n = motor angle / joint angle [1].
        motor_inertia: rotor inertia [kg m^2].
        motor_damping: motor-side viscous friction [N m s/rad].
        motor_coulomb: motor-side Coulomb friction [N m].
        cogging_amplitude: motor-side cogging torque amplitude [N m].
        cogging_periods: cogging periods per motor revolution [1].
        torque_limit: joint-side saturation of the commanded torque [N m or N].
        delay: input delay in controller samples (static: it sizes a buffer).
    """

    gear_ratio: Scalar = _leaf(1.0)
    motor_inertia: Scalar = _leaf(0.0)
    motor_damping: Scalar = _leaf(0.0)
    motor_coulomb: Scalar = _leaf(0.0)
    cogging_amplitude: Scalar = _leaf(0.0)
    cogging_periods: Scalar = _leaf(0.0)
    torque_limit: Scalar = _leaf(jnp.inf)
    delay: int = eqx.field(default=0, static=True)


class HardStops(eqx.Module):
    """Stiff spring-dampers beyond the joint's range [rad or m]; inactive by default."""

    lower_limit: Scalar = _leaf(-jnp.inf)
    upper_limit: Scalar = _leaf(jnp.inf)
    stop_stiffness: Scalar = _leaf(0.0)
    stop_damping: Scalar = _leaf(0.0)


class Joint(eqx.Module):
    """A one-degree-of-freedom joint.

    Equation of motion (rotary; replace rad by m, N m by N for prismatic):

        J ddq = u - b dq - f(dq, z) - offset - gravity sin(q - gravity_angle)
                + stop(q, dq) + cogging(q)

    with J = inertia + n^2 motor_inertia, b = damping + n^2 motor_damping and f the friction
    model named by `friction` (`diffsim.friction`).

    Attributes:
        inertia: link inertia [kg m^2], or mass [kg] for a prismatic joint.
        damping: viscous friction [N m s/rad].
        coulomb: Coulomb (sliding) friction [N m].
        static: breakaway friction [N m], >= coulomb (Stribeck, LuGre).
        stribeck_velocity: velocity scale of the Stribeck decay [rad/s].
        bristle_stiffness: LuGre sigma_0 [N m/rad].
        bristle_damping: LuGre sigma_1 [N m s/rad].
        offset: constant bias torque [N m] (the EMPS `offset`).
        gravity: m g l of the link [N m]; zero for a horizontal axis.
        gravity_angle: angle at which gravity exerts no torque (hanging down) [rad].
        drive: motor and transmission.
        stops: hard stops.
        friction: which friction model acts (static).
        kind: "rotary" or "prismatic" (static).
        terms: which of `TERMS` are computed (static). All by default; leaving out those a
            model does not use skips their sines in every substep (2-5x faster), and their
            gradients are then zero rather than computed at zero.
    """

    inertia: Scalar = _leaf(1.0)
    damping: Scalar = _leaf(0.0)
    coulomb: Scalar = _leaf(0.0)
    static: Scalar = _leaf(0.0)
    stribeck_velocity: Scalar = _leaf(0.1)
    bristle_stiffness: Scalar = _leaf(1e4)
    bristle_damping: Scalar = _leaf(0.0)
    offset: Scalar = _leaf(0.0)
    gravity: Scalar = _leaf(0.0)
    gravity_angle: Scalar = _leaf(0.0)
    drive: Drive = eqx.field(default_factory=Drive)
    stops: HardStops = eqx.field(default_factory=HardStops)
    friction: str = eqx.field(default="viscous", static=True)
    kind: str = eqx.field(default="rotary", static=True)
    terms: tuple[str, ...] = eqx.field(default=TERMS, static=True, converter=tuple)

    def __check_init__(self):
        if unknown := set(self.terms) - set(TERMS):
            raise ValueError(f"terms must be among {TERMS}, got {sorted(unknown)}")
        if self.friction not in FRICTIONS:
            raise ValueError(f"friction must be one of {FRICTIONS}, got {self.friction!r}")
        if self.kind not in JOINT_KINDS:
            raise ValueError(f"kind must be one of {JOINT_KINDS}, got {self.kind!r}")

    @property
    def total_inertia(self) -> Scalar:
        """Link plus reflected motor inertia [kg m^2 or kg]."""
        return self.inertia + self.drive.gear_ratio**2 * self.drive.motor_inertia

    @property
    def total_damping(self) -> Scalar:
        """Link plus reflected motor viscous friction [N m s/rad or N s/m]."""
        return self.damping + self.drive.gear_ratio**2 * self.drive.motor_damping

    @property
    def reflected_coulomb(self) -> Scalar:
        """Motor Coulomb friction seen at the joint [N m or N]."""
        return self.drive.gear_ratio * self.drive.motor_coulomb

    def conservative_torque(self, position: ArrayLike) -> Scalar:
        """Position-dependent torques: gravity and cogging [N m]."""
        torque = jnp.zeros_like(position)
        if "gravity" in self.terms:
            torque = torque - self.gravity * jnp.sin(position - self.gravity_angle)
        if "cogging" in self.terms:
            # Motor angle n q; `cogging_periods` ripples per motor revolution.
            n, d = self.drive.gear_ratio, self.drive
            torque = torque + n * d.cogging_amplitude * jnp.sin(d.cogging_periods * n * position)
        return torque

    def stop_torque(self, position: ArrayLike, velocity: ArrayLike) -> Scalar:
        """Spring-damper reaction beyond the limits; pushes back, never pulls [N m]."""
        if "stops" not in self.terms:
            return jnp.zeros_like(position)
        s = self.stops
        below = jnp.minimum(position - s.lower_limit, 0.0)
        above = jnp.maximum(position - s.upper_limit, 0.0)
        penetration = below + above
        inside = penetration != 0.0
        torque = -s.stop_stiffness * penetration - jnp.where(inside, s.stop_damping * velocity, 0.0)
        # A damper can pull the link back into the stop as it leaves; clip that off.
        return jnp.where(penetration > 0, jnp.minimum(torque, 0.0), jnp.maximum(torque, 0.0))

    def saturate(self, command: ArrayLike) -> Scalar:
        """Clip a commanded joint torque at the drive's limit."""
        limit = self.drive.torque_limit
        return jnp.clip(command, -limit, limit)


def replace(joint: Joint, **values) -> Joint:
    """A copy of `joint` with some fields (of the joint, its drive or its stops) replaced."""
    drive = {k: values.pop(k) for k in list(values) if k in _fields(Drive)}
    stops = {k: values.pop(k) for k in list(values) if k in _fields(HardStops)}
    if drive:
        values["drive"] = dataclasses.replace(joint.drive, **drive)
    if stops:
        values["stops"] = dataclasses.replace(joint.stops, **stops)
    return dataclasses.replace(joint, **values)


def _fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}
