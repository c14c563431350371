"""tune: impedance gains a clinician can trust.

Passivity (Colgate and Schenkel) and coupled stability (Elery Appendix B) of sampled PD laws,
and gain tuning through `diffsim.simulate` with every limit a constraint (an augmented
Lagrangian around a projected gradient), robust over a posterior; one entry for every task,
`tune(joint, Task(...))` or `tune(leg_joints, WalkingTask(...))`, one result `TunedGains`.
`SampledLoop` is the one home of the sampled loop's passivity and stability maths.

Names are loaded on first use (PEP 562), so `diffsim --help` does not pay for importing JAX,
and walking tuning (MuJoCo MJX and the leg, about a second) only when asked for.
"""

from diffsim._lazy import lazy_exports

_EXPORTS = {
    "check_gains": "._check",
    "STRUCTURES": "._objectives",
    "Task": "._objectives",
    "build_controller": "._objectives",
    "controller_gains": "._objectives",
    "default_reference": "._objectives",
    "evaluate": "._objectives",
    "gain_unit": "._objectives",
    "impedance_chirp": "._objectives",
    "rendered_impedance": "._objectives",
    "OBJECTIVE_NAMES": "._objectives",
    "Progress": "._solver",
    "SampledLoop": "._loop",
    "StabilityRequirement": "._loop",
    "HUMAN_STIFFNESS": "._options",
    "Constraints": "._options",
    "Solver": "._options",
    "default_margin": "._options",
    "TunedGains": "._result",
    "batch_joints": "._optimise",
    "default_baseline": "._optimise",
    "default_bounds": "._optimise",
    "default_targets": "._optimise",
    "gains_document": "._document",
    "project_halfspace_box": "._projection",
    "tune": "._optimise",
    "verify": "._verify",
    "is_passive": "._passivity",
    "passivity_limit": "._passivity",
    "passivity_margin": "._passivity",
    "pd_law": "._passivity",
    "required_damping": "._passivity",
    "load_posterior": "diffsim.documents.posterior",
    "regions_figure": ".report._regions",
    "stability_boundary": ".report._regions",
    "characteristic_polynomial": "._stability",
    "closed_loop_poles": "._stability",
    "discrete_plant": "._stability",
    "margins": "._stability",
    "spectral_radius": "._stability",
    "stability_limit": "._stability",
    "stability_region": "._stability",
    "WalkingDetails": "._result",
    "WalkingSolver": "._options",
    "WalkingTask": "._walking_task",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS, globals())


def __dir__():
    return __all__
