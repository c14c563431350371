"""Friction models, one module each.

Every model exposes the same three pure functions of a `Joint` (so they `vmap` and `grad`):

- `step(joint, bristle, velocity, dt) -> (bristle, smooth_torque, slip_threshold)`: one
  integrator substep. `smooth_torque` opposes motion and is applied explicitly;
  `slip_threshold` >= 0 is the magnitude of the set-valued (Coulomb-like) part, which the
  integrator applies implicitly (see `diffsim._integrator`), so a joint under a load below
  breakaway holds still exactly instead of creeping.
- `slip_at_rest(joint) -> slip_threshold` at zero velocity, in closed form (the integrator
  needs it at every reversal; a second `step` at v = 0 would evaluate the model twice).
- `steady_state(joint, velocity)`: the friction-velocity curve at constant velocity, without
  the viscous term (for plots and the inverse model).
- `PARAMETERS`: the joint fields the model reads, besides `damping`.
"""

from types import ModuleType

from . import _coulomb, _lugre, _stribeck, _viscous

MODELS: dict[str, ModuleType] = {
    "viscous": _viscous,
    "coulomb": _coulomb,
    "stribeck": _stribeck,
    "lugre": _lugre,
}


def model(name: str) -> ModuleType:
    """The friction module for a `Joint.friction` name."""
    return MODELS[name]


def parameters(name: str) -> tuple[str, ...]:
    """Joint fields a friction model uses, `damping` first."""
    return ("damping",) + MODELS[name].PARAMETERS
