"""Identified models into the simulators people use: MJCF, URDF, randomization ranges.

One function per `diffsim export MODEL.json` form; each returns the text to write and one
warning per identified term the format cannot hold (the CLI prints them).
"""

from ._mjcf import joint_mjcf as joint_mjcf
from ._mjcf_into import into_mjcf as into_mjcf
from ._ranges import posterior_samples as posterior_samples
from ._ranges import randomization_ranges as randomization_ranges
from ._terms import Exported as Exported
from ._urdf import into_urdf as into_urdf
from ._urdf import joint_urdf as joint_urdf
