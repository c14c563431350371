"""`walking_gains`: Table IV/V at a walking speed, adapted where the table does not walk this
leg (`simulate_walking`'s default gains).

Table V's rows walk this leg through the gait acceptance at 1.1 and 1.3 m/s. At 1.6 m/s they
do not (stance 0.735 of a 1.052 s stride against Table V's 0.807 s, peak knee 73.8 deg, the
ankle at its 130 N m limit 115 ms in 3 strides): the touchdown state (t_sw to t_td) lasts
0.06 s, too short for the swing heel to come down 18 mm, so the heel lands late and ahead;
the stance ankle then trails the reference by 4-7 deg and reaches q_a,po 0.25 s late while
the hip waits. Searched through the simulator in vmapped batches of 6 walks of 3-5 strides
at 1.6 m/s (`benchmarks/walking_gait.py --search` walks the result and its ablations), with
the ankle's torque limit as a constraint (a candidate whose ankle command reaches it is out):

- swing (touchdown) timing: t_sw 0.02 s earlier, so touchdown lasts 0.08 s as at 1.1 m/s;
- push-off timing: t_po 0.04 s later, so push-off ends after the reference's toe-off
  (phase 0.68, at 1.1 and 1.3 m/s 0.69-0.70) instead of before it (0.63), where swing's stiff
  knee pulled the loaded foot off the ground with the knee at its torque limit;
- push-off ankle stiffness 458 -> 300 N m/rad: the ankle stays under its torque limit (with
  458 it saturated 27-230 ms per walk, 350 still 27 ms);
- push-off knee stiffness 458 -> 700 N m/rad: the knee follows the reference's flexion at
  toe-off instead of overshooting in swing (with the ankle equilibrium at 0.04 rad: peak
  knee 71.6, 70.6, 69.8, 69.1, 68.8 deg with 350, 458, 600, 700, 800; 800 lengthened stance);
- early-stance ankle equilibrium 0 -> 0.045 rad: the ankle reaches q_a,ms while the hip is
  on time. Push-off and swing timing and gains alone left the strides at 1.02-1.05 s; 0.05
  rad with them gave strides near 0.80 s but a toe scuff in swing (a stance share of 0.81).

The adapted walk sits in a narrow basin: the push-off ankle stiffness at 280 instead of 300
N m/rad scuffed the toe in one stride of four. t_td and q_a,po are the table's, so the
nominal stride time (`stride_period`) is Table V's. Below 1.3 m/s the gains are the table's;
between 1.3 and 1.6 m/s the changes are linear in speed, as Table V is between its rows
(walked only at 1.3 and 1.6). The amputee rows are the table's (not searched).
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
    "push_off_knee_stiffness": (0.0, 242.0),  # N m/rad: 458 -> 700
    "push_off_time": (0.0, 0.04),  # s: 0.30 -> 0.34
    "swing_time": (0.0, -0.02),  # s: 0.54 -> 0.52
    "early_stance_ankle_equilibrium": (0.0, 0.045),  # rad: 0 -> 0.045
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
