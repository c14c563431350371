"""diffsim: a differentiable JAX simulator of actuator and leg dynamics."""

from ._errors import InputError as InputError, SimulationError as SimulationError
from ._recording import Channel as Channel, Recording as Recording, Trial as Trial
