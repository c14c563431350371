"""The knee-ankle leg on MuJoCo MJX: model, walking controllers, reference gait, walking.

from diffsim import leg
recording = leg.simulate_walking(speed=1.1, strides=10)
"""

from ._ankle_law import AnkleLaw as AnkleLaw
from ._leg_gains import adaptation as adaptation
from ._leg_gains import walking_gains as walking_gains
from ._leg_joints import LegJoints as LegJoints
from ._leg_joints import elery_joints as elery_joints
from ._mjx_model import CONVERGED_ITERATIONS as CONVERGED_ITERATIONS
from ._mjx_model import leg_mjx_model as leg_mjx_model
from ._model import leg_mjcf as leg_mjcf
from ._model import leg_model as leg_model
from ._reference_gait import ReferenceGait as ReferenceGait
from ._reference_gait import load_reference_gait as load_reference_gait
from ._simulate_leg import LegTrajectory as LegTrajectory
from ._simulate_leg import simulate_leg as simulate_leg
from ._simulate_walking import simulate_walking as simulate_walking
from ._stride_figures import StrideFigures as StrideFigures
from ._stride_figures import stride_figures as stride_figures
from ._stride_figures import trial_stride_figures as trial_stride_figures
from ._walking_controller import STATES as STATES
from ._walking_controller import WalkingController as WalkingController
from ._walking_controller import WalkingGains as WalkingGains
from ._walking_controller import table_gains as table_gains
from ._walking_loss import trial_loss as trial_loss
from ._walking_loss import walking_controller as walking_controller
from ._walking_loss import walking_loss as walking_loss
from ._walking_trial import WalkingTrial as WalkingTrial
from ._walking_trial import walking_trial as walking_trial
