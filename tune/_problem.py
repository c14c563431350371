"""The tuning problem as the optimiser sees it: scaled gains x, an objective f(x) and
constraints g(x) <= 0, all through `diffsim.simulate` (vmapped over posterior samples).

x are the gains divided by their upper bounds and then stretched by the square root of the
objective's curvature at the start (`curvature`): gains of very different magnitudes and
sensitivities (K_p 50 N m/rad in a box to 750, K_d 0.1 N m s/rad) become coordinates along
which f bends alike, so a first-order step moves every gain (in box units the condition number
of the impedance cost is ~450, and K_d crawled); the feasible set
X the optimiser projects onto is the passivity half-space cut by the gain box (closed form,
`project_halfspace_box`). Everything else is a constraint g_i(x) <= 0 made dimensionless:

- `torque_limit`, `velocity_limit`: peak |command| / limit - 1, peak |velocity| / limit - 1;
- per human stiffness K_h, from the root tests of `SampledLoop.requirement_radii`:
  `stability_kh_K` on |z|max / (1 - radius margin), `gain_margin_kh_K` on |z|max of the loop
  with both gains times the required gain margin, `phase_margin_kh_K` on the worst |z|max of
  the loop turned by up to the required phase margin; each as log|z| / (T w_h), w_h =
  max(sqrt(K_h / I), b / I) the coupled joint's natural rate: a pole's decay rate over that
  rate, of order one (|z| itself sits within 1e-3 of 1 at a 1 kHz tick, and a constraint on
  it moves no optimiser).

With samples, each g_i is the value that `fraction` of the samples stay below (the weighted
upper quantile), so a feasible point meets every constraint for that share. Each g_i is
tightened by `SLACK`, so the multiplier method's approach from outside ends inside.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

import diffsim

from . import _objectives as O
from ._loop import SampledLoop, StabilityRequirement

SLACK = 1e-3  # each dimensionless constraint is required to hold with this much to spare


class Problem(NamedTuple):
    """The arrays an optimisation depends on (a pytree, traced by the jitted steps)."""

    joints: diffsim.Joint  # leading sample axis, maybe padded and sharded
    weights: Float[Array, " samples"]  # 1 per sample, 0 per padding row
    task: O.Task
    scale: Float[Array, " gains"]
    a: Float[Array, " gains"]
    c: Float[Array, ""]
    bounds: tuple[Float[Array, " gains"], Float[Array, " gains"]]
    reference: Float[Array, ""]  # the objective at the projected start (f is divided by it)


class Static(NamedTuple):
    """The static options (hashable: one compiled step per structure, shapes and options)."""

    structure: str
    stability: StabilityRequirement
    fraction: float
    samples: int  # real (unpadded) rows
    torque_limit: float
    velocity_limit: float


def constraint_names(static: Static) -> tuple[str, ...]:
    names = [n for n in ("torque_limit", "velocity_limit") if math.isfinite(getattr(static, n))]
    for kh in static.stability.human_stiffness:
        names += [f"stability_kh_{kh:g}", f"gain_margin_kh_{kh:g}", f"phase_margin_kh_{kh:g}"]
    return tuple(names)


def gains_of(x, problem: Problem, static: Static) -> dict:
    return dict(zip(O.STRUCTURES[static.structure], x * problem.scale, strict=True))


def terms(x, problem: Problem, static: Static) -> tuple[Float[Array, ""], Float[Array, " m"]]:
    """(f(x): the weighted mean task cost over samples / the start's, g(x) [m])."""
    g = gains_of(x, problem, static)
    f, out = _objective(x, problem, static)
    w = problem.weights
    rows = []
    for name in ("torque", "velocity"):
        limit = getattr(static, f"{name}_limit")
        if math.isfinite(limit):
            rows.append(out[f"peak_{name}"] / limit - 1.0)
    loop = jax.vmap(lambda j: SampledLoop.from_joint(j, problem.task.inputs.sample_period))(
        problem.joints
    )
    requirement = static.stability
    for kh in requirement.human_stiffness:
        radii = jax.vmap(lambda lp, k=kh: lp.requirement_radii(g["kp"], g["kd"], k, requirement))(
            loop
        )
        radii = radii.at[:, 0].divide(1.0 - requirement.radius_margin)
        rate = jnp.maximum(jnp.sqrt(kh / loop.inertia), loop.damping / loop.inertia)
        rows += list((jnp.log(radii) / (loop.sample_period * rate[:, None])).T)
    if not rows:
        return f, jnp.zeros((0,))
    values = jnp.stack(rows)  # [m, rows]
    return f, jax.vmap(lambda v: upper_quantile(v, w, static))(values) + SLACK


def _objective(x, problem: Problem, static: Static):
    """(f(x), every simulated term per sample)."""
    out = _simulated(x, problem, static)
    w = problem.weights
    return jnp.sum(w * out["cost"]) / jnp.sum(w) / problem.reference, out


def _simulated(x, problem: Problem, static: Static) -> dict:
    """Every simulated term per sample, differentiated in forward mode whatever asks.

    A tuning has two to four gains and hundreds of sampled joints over thousands of ticks:
    the Jacobian of the terms by one forward pass per gain costs less than one reverse pass
    through the checkpointed simulation (which recomputes every tick and walks the substep
    loop backwards), so the derivative rule computes that Jacobian and a reverse-mode
    caller (`jax.grad`) only transposes its product with the tangent.
    """

    def simulate(y):
        controller = O.build_controller(static.structure, gains_of(y, problem, static))
        return jax.vmap(lambda j: O.evaluate(j, controller, problem.task))(problem.joints)

    @jax.custom_jvp
    def terms_of(y):
        return simulate(y)

    @terms_of.defjvp
    def _(primals, tangents):
        (y,), (dy,) = primals, tangents
        basis = jnp.eye(y.shape[0], dtype=y.dtype)
        value, columns = jax.vmap(lambda e: jax.jvp(simulate, (y,), (e,)), out_axes=(None, 0))(
            basis
        )
        return value, jax.tree.map(lambda c: jnp.tensordot(dy, c, axes=1), columns)

    return terms_of(x)


def upper_quantile(values: Float[Array, " rows"], weights, static: Static) -> Float[Array, ""]:
    """The value at least `fraction` of the real rows lie at or below (padding rows, weight
    0, never count); the largest without samples."""
    ranked = jnp.sort(jnp.where(weights > 0, values, -jnp.inf))[::-1]
    k = min(int(math.floor((1.0 - static.fraction) * static.samples)), static.samples - 1)
    return ranked[k]


@functools.partial(jax.jit, static_argnames="static")
def objective_scale(x0, problem: Problem, static: Static) -> Float[Array, ""]:
    """The start's mean cost (f is divided by it so the line search starts at the right
    scale, and the residual is relative); 1 when it is 0 or not finite. Jitted: run eagerly,
    the simulation and root tests dispatch (and compile) primitive by primitive, some 150
    programs and most of a small tuning's time."""
    f, _ = terms(x0, problem._replace(reference=jnp.ones(())), static)
    return jnp.where(jnp.isfinite(f) & (f > 0), f, 1.0)


# Coordinates are stretched by sqrt(curvature) within these factors: beyond them the start's
# curvature says more about where the start is (a plateau, a kink) than about the problem.
STRETCH = (0.1, 1e3)


@functools.partial(jax.jit, static_argnames="static")
def curvature(x, problem: Problem, static: Static) -> Float[Array, " n"]:
    """The diagonal of the Hessian of f at x (forward over reverse, one column per gain)."""

    def f(y):  # the objective alone (the root tests of g have no forward derivative)
        return _objective(y, problem, static)[0]

    grad = jax.grad(f)
    eye = jnp.eye(x.shape[0])
    return jax.vmap(lambda e: jnp.vdot(e, jax.jvp(grad, (x,), (e,))[1]))(eye)


def stretch(h) -> np.ndarray:
    """sqrt(h) per coordinate, kept within `STRETCH`; 1 where h is not a positive number."""
    h = np.asarray(h, dtype=float)
    usable = np.isfinite(h) & (h > 0)
    return np.where(usable, np.clip(np.sqrt(np.where(usable, h, 1.0)), *STRETCH), 1.0)


def sample_count(joints) -> int:
    return int(np.shape(jax.tree.leaves(joints)[0])[0])
