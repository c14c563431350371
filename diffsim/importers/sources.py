"""Channel specs `ROLE=SOURCE[*SCALE][:UNIT]`, and SOURCE as `NAME[.FIELD...][[KEY]]`.

One syntax for every reader: NAME is a column (name or 0-based index), a MAT variable or a
ROS 2 topic; FIELDs go into a MAT struct or a message (`log.q`, `/imu.angular_velocity.z`);
KEY picks one entry of an array: a 0-based index (`data[1]`: column 1 of a 2-D variable) or,
in a ROS 2 JointState, a joint name (`/joint_states.position[knee]`). SI value = raw value *
SCALE * factor(UNIT), e.g. `torque=vir*gtau` (EMPS: volts times N/V) or
`torque=/motor/current.data*0.0906:N m` (amperes times N m/A).
"""

from __future__ import annotations

import dataclasses
import math
import re

from .._errors import InputError
from .._units import ROLES, UNITS, role_unit, to_si

_SPEC = re.compile(r"^(?P<role>[^=]+)=(?P<source>[^*:]+)(\*(?P<scale>[^:]+))?(:(?P<unit>.+))?$")
_SOURCE = re.compile(r"^(?P<name>[^.\[\]]+)(?P<fields>(\.[^.\[\]]+)*)(\[(?P<key>[^\[\]]+)\])?$")


@dataclasses.dataclass(frozen=True)
class Source:
    """Where a channel's values are: `name`, then `fields` into it, then entry `key`."""

    text: str
    name: str
    fields: tuple[str, ...] = ()
    key: int | str | None = None

    @property
    def index(self) -> int | None:
        """`key` when it is a 0-based index."""
        return self.key if isinstance(self.key, int) else None


@dataclasses.dataclass(frozen=True)
class ChannelSpec:
    """One parsed `ROLE=SOURCE[*SCALE][:UNIT]`; `unit` None means the values are SI already."""

    text: str
    role: str
    source: str
    scale: str | None
    unit: str | None

    @property
    def where(self) -> Source:
        return parse_source(self.source)


def parse_source(text: str) -> Source:
    """`NAME[.FIELD...][[KEY]]` into a `Source`; `InputError` if it is none."""
    m = _SOURCE.match(text.strip())
    if m is None or not m["name"].strip():
        raise InputError(f"source {text!r} is not NAME[.FIELD][[KEY]] (e.g. data[1], log.q[0])")
    fields = tuple(f.strip() for f in m["fields"].split(".")[1:])
    key = m["key"]
    if key is not None:
        key = key.strip().strip("\"'")
        key = int(key) if key.isdigit() else key
    return Source(text.strip(), m["name"].strip(), fields, key)


def parse_channel(text: str, *, joint: str = "rotary") -> ChannelSpec:
    """Parse and check one channel spec; `InputError` naming what is wrong."""
    m = _SPEC.match(text.strip())
    if m is None:
        raise InputError(f"channel spec {text!r} is not ROLE=SOURCE[*SCALE][:UNIT]")
    role, source = m["role"].strip(), m["source"].strip()
    scale = None if m["scale"] is None else m["scale"].strip()
    unit = None if m["unit"] is None else m["unit"].strip()
    if role not in ROLES:
        raise InputError(
            f"channel spec {text!r}: unknown role {role!r} (known: {', '.join(ROLES)})"
        )
    if unit is not None:
        if unit not in UNITS:
            raise InputError(
                f"channel spec {text!r}: unknown unit {unit!r} (known: {', '.join(UNITS)})"
            )
        expected = role_unit(role, joint)
        if to_si(unit)[0] != expected:
            raise InputError(
                f"channel spec {text!r}: {unit} is not a unit of {role} for a {joint} joint "
                f"(SI: {expected})"
            )
    return ChannelSpec(text, role, source, scale, unit)


def finite_scale(value: float, text: str, role: str, path) -> float:
    """`value`, the scale `text` of `role`, if finite; else `InputError`."""
    if not math.isfinite(value):
        raise InputError(f"{role}: scale {text!r} is not finite", path=path)
    return value
