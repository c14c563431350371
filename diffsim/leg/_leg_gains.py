"""`walking_gains`: Table IV/V at a walking speed, adapted where the table does not walk this
leg (`simulate_walking`'s default gains).

Table V's rows walk this leg through the gait acceptance at 1.1 and 1.3 m/s. At 1.6 m/s they
do not (stance 0.735 of a 1.052 s stride against Table V's 0.807 s, peak knee 73.8 deg, the
ankle held at its 130 N m limit for 56 ms a stride): the touchdown state (t_sw to t_td) lasts
0.06 s, too short for the swing heel to come down 18 mm, so the heel lands late and ahead;
the stance ankle then trails the reference by 4-7 deg and reaches q_a,po 0.25 s late while
the hip waits. Searched through the simulator (`benchmarks/walking_gait.py`), with the
ankle's torque limit as a constraint (a candidate whose ankle command reaches it is out):

- push-off and touchdown timing: t_sw 0.02 s earlier, so touchdown lasts 0.08 s as at
  1.1 m/s; t_po later, so push-off ends after the reference's toe-off (phase 0.64) as it does
  at 1.1 and 1.3 m/s instead of before it, where swing's stiff knee pulled the loaded foot
  off the ground with the knee at its torque limit (peak knee 73.8 deg);
- push-off ankle stiffness: lower, so the ankle stays under its torque limit;
- early-stance ankle equilibrium: a little dorsiflexion, so the ankle reaches q_a,ms while
  the hip is still on time (with only the push-off changes, strides stayed 1.02-1.05 s).

t_td and q_a,po are the table's, so the nominal stride time (`stride_period`) is Table V's.
Below 1.3 m/s the gains are the table's; between 1.3 and 1.6 m/s the changes are linear in
speed, as Table V is between its rows. The amputee rows are the table's (not searched).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from ._walking_controller import ANKLE, EARLY_STANCE, KNEE, PUSH_OFF, WalkingGains, table_gains

ADAPTED_SUBJECT = "able-bodied"
ADAPTATION_SPEEDS = (1.3, 1.6)  # m/s: the changes are zero at the first, full at the last
# Change from Table IV/V at each of ADAPTATION_SPEEDS, SI units.
ADAPTATION = {
    "push_off_ankle_stiffness": (0.0, -158.0),  # N m/rad: 458 -> 300
    "push_off_time": (0.0, 0.06),  # s: 0.30 -> 0.36
    "swing_time": (0.0, -0.02),  # s: 0.54 -> 0.52
    "early_stance_ankle_equilibrium": (0.0, 0.04),  # rad: 0 -> 0.04
}


# The gains a change may touch: name -> (WalkingGains field, index into it).
CHANGEABLE = {
    "push_off_ankle_stiffness": ("stiffness", (PUSH_OFF, ANKLE)),
    "push_off_ankle_damping": ("damping", (PUSH_OFF, ANKLE)),
    "push_off_knee_stiffness": ("stiffness", (PUSH_OFF, KNEE)),
    "early_stance_ankle_equilibrium": ("equilibrium", (EARLY_STANCE, ANKLE)),
    "push_off_time": ("push_off_time", ()),
    "swing_time": ("swing_time", ()),
}


def adapted(gains: WalkingGains, changes: Mapping[str, float]) -> WalkingGains:
    """`gains` with `changes` (a name of `CHANGEABLE` -> the amount added, SI) applied."""
    fields = {}
    for name, change in changes.items():
        if name not in CHANGEABLE:
            raise InputError(f"unknown gain change {name!r}; known: {tuple(CHANGEABLE)}")
        field, index = CHANGEABLE[name]
        value = fields.get(field, getattr(gains, field))
        fields[field] = jnp.asarray(value).at[index].add(change)
    return dataclasses.replace(gains, **fields)


def adaptation(speed: float, subject: str = ADAPTED_SUBJECT) -> dict[str, float]:
    """The changes `walking_gains` applies at `speed` [m/s] (empty where there are none)."""
    if subject != ADAPTED_SUBJECT or speed <= ADAPTATION_SPEEDS[0]:
        return {}
    return {k: float(np.interp(speed, ADAPTATION_SPEEDS, v)) for k, v in ADAPTATION.items()}


def walking_gains(speed: float, subject: str = "able-bodied") -> WalkingGains:
    """Table IV + Table V at `speed` [m/s] (`table_gains`, which checks the speed and the
    subject), with this leg's adaptation (`adaptation`)."""
    return adapted(table_gains(speed, subject), adaptation(speed, subject))
