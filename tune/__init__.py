"""tune: impedance gains a clinician can trust.

Passivity (Colgate and Schenkel) and coupled stability (Elery Appendix B) of sampled PD laws,
and gain tuning through `diffsim.simulate` with every limit a constraint (an augmented
Lagrangian around a projected gradient), robust over a posterior.
"""

from ._check import check_gains as check_gains
from ._objectives import STRUCTURES as STRUCTURES
from ._objectives import Task as Task
from ._objectives import build_controller as build_controller
from ._objectives import controller_gains as controller_gains
from ._objectives import default_reference as default_reference
from ._objectives import evaluate as evaluate
from ._objectives import gain_unit as gain_unit
from ._objectives import impedance_chirp as impedance_chirp
from ._objectives import rendered_impedance as rendered_impedance
from ._document import gains_document as gains_document
from ._loop import SampledLoop as SampledLoop
from ._loop import StabilityRequirement as StabilityRequirement
from ._optimise import TunedGains as TunedGains
from ._optimise import batch_joints as batch_joints
from ._optimise import default_baseline as default_baseline
from ._optimise import default_bounds as default_bounds
from ._optimise import default_targets as default_targets
from ._optimise import tune as tune
from ._options import HUMAN_STIFFNESS as HUMAN_STIFFNESS
from ._options import Constraints as Constraints
from ._options import Solver as Solver
from ._options import default_margin as default_margin
from ._projection import project_halfspace_box as project_halfspace_box
from ._verify import verify as verify
from ._passivity import is_passive as is_passive
from ._passivity import passivity_limit as passivity_limit
from ._passivity import passivity_margin as passivity_margin
from ._passivity import pd_law as pd_law
from ._passivity import required_damping as required_damping
from ._posterior import load_posterior as load_posterior
from ._regions_plot import regions_figure as regions_figure
from ._regions_plot import stability_boundary as stability_boundary
from ._stability import characteristic_polynomial as characteristic_polynomial
from ._stability import closed_loop_poles as closed_loop_poles
from ._stability import discrete_plant as discrete_plant
from ._stability import margins as margins
from ._stability import spectral_radius as spectral_radius
from ._stability import stability_limit as stability_limit
from ._stability import stability_region as stability_region


def __getattr__(name: str):
    # Walking tuning pulls in MuJoCo MJX and the leg (about a second): only when asked for.
    if name in ("tune_walking", "WalkingTuned"):
        from . import _walking

        return getattr(_walking, name)
    raise AttributeError(f"module 'tune' has no attribute {name!r}")
