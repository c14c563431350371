"""Nested friction models solved in one compiled program: the Stribeck law with terms held.

The friction model and the free parameters' names are static structure of a fit's compiled
program (`_output_error._solve`), so fitting viscous, Coulomb and Stribeck friction one after
the other (`friction="auto"`) compiled three programs, each some 5-8 s on a laptop CPU, most
of `auto`'s time. The simpler models are the Stribeck law

    f(v) = [F_c + (F_s - F_c) exp(-(v / v_s)^2)] sign(v)

with terms held: Coulomb is F_s = F_c (the dip's amplitude is zero, so v_s is inert), viscous
is F_c = F_s = 0. Held this way (`_parameters.embed`: a mask of array leaves), the magnitude and
the slip threshold the integrator sees are the simpler model's to the bit (F_c + 0 exp(.)), the
held coordinates' Jacobian columns are exactly zero, so the solver's step leaves them where they
are (the normal equations decouple), and every fit of the three runs the Stribeck fit's program.

`Program` takes and returns a model's own coordinates: x of its own parameterisation in, and an
`OutputErrorFit` with the held coordinates' rows and columns taken out (`down`), so the
covariance, the summary and MODEL.json see the model's own parameters only (a held coordinate
has no step and no covariance column: static and stribeck_velocity of a Coulomb fit are not
estimates at all).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._parameters import Parameterisation, embed
from ._output_error import Layout, OutputErrorFit, fit_output_error, fit_output_error_batch
from ._shooting import TrialBlocks

HOST = "stribeck"
# What each model holds inside the Stribeck law: a value, or (a name) equal to that parameter.
# stribeck_velocity's value is inert (it multiplies a dip of zero amplitude); 1 keeps v / v_s
# finite.
HELD: dict[str, dict[str, float | str]] = {
    "viscous": {"coulomb": 0.0, "static": 0.0, "stribeck_velocity": 1.0},
    "coulomb": {"static": "coulomb", "stribeck_velocity": 1.0},
    HOST: {},
}
FRICTION_TERMS = ("coulomb", "static", "stribeck_velocity")


def shareable(model: str, fixed) -> bool:
    """Whether `model`'s fit can run in the Stribeck program: a nested model whose friction
    terms the user did not fix (a fixed Coulomb of a viscous fit is unused, in Stribeck's not)."""
    return model in HELD and not any(n in fixed for n in FRICTION_TERMS)


@dataclasses.dataclass(frozen=True)
class Program:
    """A model's fit solved in a host's compiled program (itself when nothing is held).

    `param` and `layout` are the model's own; `host` and `host_layout` the program's; `index`
    where the model's free coordinates sit in the host's [k].
    """

    param: Parameterisation
    problems: tuple
    layout: Layout
    host: Parameterisation
    host_layout: Layout
    index: np.ndarray

    @property
    def held(self) -> bool:
        return len(self.host.free) != len(self.param.free)

    def up(self, x: np.ndarray) -> np.ndarray:
        """The model's x [n] as the host's (held coordinates at 0: they are inert)."""
        x = np.asarray(x, dtype=np.float64)
        if not self.held:
            return x
        k = len(self.param.free)
        out = np.zeros(x.shape[:-1] + (len(self.host.free) + x.shape[-1] - k,))
        out[..., self.index] = x[..., :k]
        out[..., len(self.host.free) :] = x[..., k:]
        return out

    def down(self, fit: OutputErrorFit) -> OutputErrorFit:
        """The host's fit in the model's coordinates: the held rows and columns taken out."""
        if not self.held:
            return fit
        p, n = len(self.host.free), fit.x.size
        keep = np.concatenate([self.index, np.arange(p, n)])
        # Old column -> new; the held ones are never referenced once their block columns go.
        remap = np.full(n + 1, -1)
        remap[keep] = np.arange(keep.size)
        remap[n] = keep.size  # "no column"
        local = np.concatenate([self.index, np.arange(p, p + 6)])  # `_shooting._columns`
        blocks = tuple(
            TrialBlocks(
                np.asarray(b.position),
                np.asarray(b.residuals),
                np.asarray(b.blocks)[..., local],
                remap[np.asarray(b.columns)[:, local]],
            )
            for b in fit.blocks
        )
        return dataclasses.replace(
            fit, x=fit.x[keep], hessian=fit.hessian[np.ix_(keep, keep)], blocks=blocks
        )

    def solve(self, x0, **options) -> OutputErrorFit:
        """`fit_output_error` from the model's x0, in the host's program."""
        fit = fit_output_error(self.up(x0), self.host, self.problems, self.host_layout, **options)
        return self.down(fit)

    def solve_batch(self, x0s, **options) -> tuple[OutputErrorFit, np.ndarray, np.ndarray]:
        """`fit_output_error_batch` from the model's starts [starts, n], in the host's program."""
        best, costs, converged = fit_output_error_batch(
            self.up(x0s), self.host, self.problems, self.host_layout, **options
        )
        return self.down(best), costs, converged


def program(
    param: Parameterisation,
    problems: tuple,
    layout: Layout,
    *,
    host_names: tuple[str, ...] | None = None,
    bounds=None,
) -> Program:
    """The program a fit of `layout.friction` runs in: the Stribeck one over `host_names` (the
    Stribeck fit's physical names) where the model nests in it, else its own (None)."""
    model = layout.friction
    if host_names is None or model not in HELD or model == HOST:
        return Program(param, problems, layout, param, layout, np.arange(len(param.free)))
    held = {n: v for n, v in HELD[model].items() if n not in param.fixed}
    host, index = embed(param, host_names, held, bounds)
    host_layout = dataclasses.replace(layout, friction=HOST)
    return Program(param, problems, layout, host, host_layout, index)
