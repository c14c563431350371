"""diffsim: a differentiable JAX simulator of actuator and leg dynamics.

The package never changes global JAX settings: enable float64 yourself
(`jax.config.update("jax_enable_x64", True)`) for identification; the CLI does.
"""

from . import controllers as controllers
from . import friction as friction
from ._errors import InputError as InputError
from ._errors import SimulationError as SimulationError
from ._integrator import JointState as JointState
from ._integrator import substep as substep
from ._joint import Drive as Drive
from ._joint import HardStops as HardStops
from ._joint import Joint as Joint
from ._joint import replace as replace
from ._model import Model as Model
from ._model import controller_from_spec as controller_from_spec
from ._model import controller_spec as controller_spec
from ._model import joint_from_parameters as joint_from_parameters
from ._model import joint_parameters as joint_parameters
from ._model import load_model as load_model
from ._model import model_document as model_document
from ._model import parse_model as parse_model
from ._recording import Channel as Channel
from ._recording import Recording as Recording
from ._recording import Trial as Trial
from ._sensor import Sensor as Sensor
from ._simulate import Trajectory as Trajectory
from ._simulate import TrialInputs as TrialInputs
from ._simulate import simulate as simulate
from ._simulate import trial_inputs as trial_inputs
from ._trials import controller_from_trial as controller_from_trial
from ._trials import free_swing as free_swing
from ._trials import inputs_from_trial as inputs_from_trial
from ._trials import position_chirp as position_chirp
from ._trials import sine as sine
from ._trials import step as step
from ._trials import torque_chirp as torque_chirp
