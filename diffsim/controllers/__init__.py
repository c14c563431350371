"""Discrete-time controllers: each an immutable module with `init` and `step`."""

from ._admittance import Admittance as Admittance
from ._base import AbstractController as AbstractController
from ._base import BackwardDifference as BackwardDifference
from ._base import Sample as Sample
from ._cascade import Cascade as Cascade
from ._feedforward import FrictionFeedforward as FrictionFeedforward
from ._pd import PD as PD
from ._pi import PI as PI
from ._playback import Playback as Playback
from ._torque import TorqueControl as TorqueControl
