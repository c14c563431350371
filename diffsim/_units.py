"""Units: the spellings a log may use, and their factor to SI.

Inside diffsim every quantity is SI at the joint side: rad, rad/s, N m for a rotary joint;
m, m/s, N for a prismatic one.
"""

from __future__ import annotations

import dataclasses
import math

# unit -> (SI unit, factor to multiply by)
_TO_SI: dict[str, tuple[str, float]] = {
    "rad": ("rad", 1.0),
    "deg": ("rad", math.pi / 180.0),
    "m": ("m", 1.0),
    "mm": ("m", 1e-3),
    "rad/s": ("rad/s", 1.0),
    "deg/s": ("rad/s", math.pi / 180.0),
    "m/s": ("m/s", 1.0),
    "mm/s": ("m/s", 1e-3),
    "rad/s^2": ("rad/s^2", 1.0),
    "m/s^2": ("m/s^2", 1.0),
    "N": ("N", 1.0),
    "Nm": ("N m", 1.0),
    "N m": ("N m", 1.0),
    "N*m": ("N m", 1.0),
    "A": ("A", 1.0),
    "mA": ("A", 1e-3),
    "V": ("V", 1.0),
    "s": ("s", 1.0),
    "ms": ("s", 1e-3),
    "1": ("1", 1.0),
}

UNITS = tuple(_TO_SI)

# The largest sample rate taken as meant [Hz]: above it a rate is a typo (1e12) or a period
# given as a rate, and k / rate time grids or per-tick buffers would not fit in memory.
MAX_SAMPLE_RATE = 1e7
# The smallest [Hz]: one sample in 1000 s. Below it the spacing is a unit mix-up (time in
# 1e300 s steps) and every rate-derived number (periods, horizons, margins) over- or underflows.
MIN_SAMPLE_RATE = 1e-3

# role -> SI unit for (rotary, prismatic)
_ROLE_UNITS: dict[str, tuple[str, str]] = {
    "time": ("s", "s"),
    "position": ("rad", "m"),
    "reference": ("rad", "m"),
    "velocity": ("rad/s", "m/s"),
    "torque": ("N m", "N"),
    "torque_measured": ("N m", "N"),
    "external": ("N m", "N"),
    "current": ("A", "A"),
    "voltage": ("V", "V"),
    "grf": ("N", "N"),
    "phase": ("1", "1"),
}

ROLES = tuple(_ROLE_UNITS)


def to_si(unit: str) -> tuple[str, float]:
    """(SI unit, factor) for a unit spelling; `KeyError` if unknown."""
    return _TO_SI[unit]


def role_unit(role: str, joint: str) -> str:
    """The SI unit of a channel role for a rotary or prismatic joint."""
    base = role.rsplit(".", 1)[-1]  # "knee.position" -> "position"
    rotary, prismatic = _ROLE_UNITS[base]
    return rotary if joint == "rotary" else prismatic


# Parameters that scale with the torque: a fit that cannot tell the torque scale (free swings
# only: no trial applies a torque) fixes the inertia to 1 and gives these as ratios to it.
_TORQUE_SCALED = frozenset(
    {"damping", "coulomb", "static", "bristle_stiffness", "bristle_damping", "offset", "gravity"}
)


def parameter_unit(name: str, joint: str, per_unit_inertia: bool = False) -> str:
    """The SI unit of a joint parameter (DESIGN.md names).

    per_unit_inertia: the fit's values are ratios to an inertia fixed at 1 (the torque scale
    unknown): the torque-scaled parameters are then per unit inertia, e.g. damping in
    N m s/rad / (kg m^2), and the inertia itself is the unit, "1 (fixed)".
    """
    if per_unit_inertia and name == "inertia":
        return "1 (fixed: the unit)"
    unit = _parameter_unit(name, joint)
    if per_unit_inertia and name in _TORQUE_SCALED:
        return f"{unit} / ({_parameter_unit('inertia', joint)})"
    return unit


@dataclasses.dataclass(frozen=True)
class ImpedanceUnits:
    """SI units of a joint's impedance terms: gains, inertia, damping, stiffness, torque."""

    angle: str
    torque: str
    inertia: str
    stiffness: str  # K_p, K_h
    damping: str  # b, K_d, B_h, passivity margins


def impedance_units(joint: str) -> ImpedanceUnits:
    """The units of gains and their limits on a rotary (N m/rad) or prismatic (N/m) joint."""
    return ImpedanceUnits(
        angle=_parameter_unit("gravity_angle", joint),
        torque=_parameter_unit("offset", joint),
        inertia=_parameter_unit("inertia", joint),
        stiffness=_parameter_unit("stop_stiffness", joint),
        damping=_parameter_unit("damping", joint),
    )


def _parameter_unit(name: str, joint: str) -> str:
    angle, torque = ("rad", "N m") if joint == "rotary" else ("m", "N")
    return {
        "inertia": "kg m^2" if joint == "rotary" else "kg",
        "damping": f"{torque} s/{angle}",
        "coulomb": torque,
        "static": torque,
        "stribeck_velocity": f"{angle}/s",
        "bristle_stiffness": f"{torque}/{angle}",
        "bristle_damping": f"{torque} s/{angle}",
        "offset": torque,
        "gravity": torque,
        "gravity_angle": angle,
        "gear_ratio": "1",
        "motor_inertia": "kg m^2",
        "motor_damping": "N m s/rad",
        "motor_coulomb": "N m",
        "cogging_amplitude": "N m",
        "cogging_periods": "1",
        "torque_limit": torque,
        "lower_limit": angle,
        "upper_limit": angle,
        "stop_stiffness": f"{torque}/{angle}",
        "stop_damping": f"{torque} s/{angle}",
    }[name]
