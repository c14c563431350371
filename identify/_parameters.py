"""Which parameters a fit frees, and the smooth transforms that keep them in bounds.

The optimiser works on an unconstrained vector `x`; each free physical parameter p is

    p = s exp(x)                       positive (inertia, stribeck_velocity, bristle_stiffness, gravity)
    p = s softplus(x) / log 2          non-negative (damping, coulomb, static, bristle_damping)
    p = p0 + s x                       signed (offset, gravity_angle)
    p = lo + (hi - lo) sigmoid(x)      with `--bounds NAME=LO:HI`

with s the starting value's magnitude, so every x starts near 0 with a comparable scale (the
Levenberg-Marquardt damping is isotropic in x). Covariances are mapped back by the chain rule
dp/dx.

What is free depends on the friction model and on what the trials can tell:

- `inertia`, `damping` and the friction model's terms always (`diffsim.friction.parameters`);
  with no trial that applies a torque (free swings only) the inertia cannot be told from a
  common scale of all torques, so it is fixed to 1 and the rest are ratios to it;
- `offset` when some trial applies a torque;
- `gravity` and `gravity_angle` for a rotary joint when some trial has gravity (free swings,
  or trials whose metadata says `"gravity": true`); chirps are taken to be horizontal, so the
  gravity term acts only in the trials that have it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from diffsim import InputError, friction
from diffsim.documents.model import _NONNEGATIVE as _MODEL_NONNEGATIVE
from diffsim.documents.model import _POSITIVE as _MODEL_POSITIVE
from diffsim.documents.model import PARAMETER_NAMES, _check_value

_POSITIVE = ("inertia", "stribeck_velocity", "bristle_stiffness", "gravity")
_NONNEGATIVE = ("damping", "coulomb", "static", "bristle_damping")
_LOG2 = math.log(2.0)


def physical_names(
    friction_model: str, *, joint: str, torque: bool, gravity: bool
) -> tuple[str, ...]:
    """Every physical parameter a fit of this friction model touches (free or fixed)."""
    names = ("inertia",) + friction.parameters(friction_model)
    if torque:
        names += ("offset",)
    if gravity and joint == "rotary":
        names += ("gravity", "gravity_angle")
    return names


def _kind_and_scale(name: str, start: float, bounds) -> tuple[str, float, float]:
    """(transform kind, scale, center) of a parameter starting at `start`."""
    if bounds is not None:
        return "logistic", 1.0, 0.0
    magnitude = abs(start) if start != 0 else 1.0
    if name in _POSITIVE:
        return "log", max(start, 1e-12), 0.0
    if name in _NONNEGATIVE:
        return "softplus", max(start, 1e-3 * magnitude, 1e-9), 0.0
    return "linear", 1.0 if name == "gravity_angle" else magnitude, start


def _forward(kind: str, x, scale, center, low, high, xp=jnp):
    if kind == "log":
        return scale * xp.exp(xp.clip(x, -40.0, 40.0))
    if kind == "softplus":
        return scale * xp.logaddexp(x, 0.0) / _LOG2
    if kind == "linear":
        return center + scale * x
    return low + (high - low) * 0.5 * (1.0 + xp.tanh(0.5 * x))


def _inverse(kind: str, p: float, scale, center, low, high) -> float:
    if kind == "log":
        return math.log(p / scale)
    if kind == "softplus":
        y = max(p, 1e-12 * scale) * _LOG2 / scale
        return y + math.log(-math.expm1(-y)) if y < 30 else y
    if kind == "linear":
        return (p - center) / scale
    u = min(max((p - low) / (high - low), 1e-9), 1 - 1e-9)
    return math.log(u / (1 - u))


class Parameterisation(eqx.Module):
    """The free physical parameters, their transforms, and the fixed ones.

    Names and transform kinds are static; scales, centres, bounds and fixed values are array
    leaves, so fits from different starting points share one compiled function.

    A coordinate may be held (`held` 1, `embed`): its value is then `held_value` plus
    `tie_weight` times the value of free coordinate `tie`, whatever x says, so its Jacobian
    column is zero and the solver never moves it. A simpler friction model is so the Stribeck
    law with some terms held (viscous: no Coulomb, no dip; Coulomb: static = coulomb), and its
    fit shares the Stribeck fit's compiled program (`identify.lsq._shared`). The mask is array
    leaves, not structure: it does not recompile.
    """

    free: tuple[str, ...] = eqx.field(static=True)
    kinds: tuple[str, ...] = eqx.field(static=True)
    fixed: tuple[str, ...] = eqx.field(static=True)
    scale: Float[Array, " free"]
    center: Float[Array, " free"]
    low: Float[Array, " free"]
    high: Float[Array, " free"]
    fixed_values: Float[Array, " fixed"]
    held: Float[Array, " free"]
    held_value: Float[Array, " free"]
    tie: Int[Array, " free"]
    tie_weight: Float[Array, " free"]

    def physical(self, x: Float[Array, " free"]) -> dict:
        """name -> value (JAX scalars) of every parameter, from the unconstrained vector."""
        values = {}
        if self.free:
            p = jnp.stack(
                [
                    _forward(k, x[i], self.scale[i], self.center[i], self.low[i], self.high[i])
                    for i, k in enumerate(self.kinds)
                ]
            )
            p = jnp.where(self.held > 0, self.held_value + self.tie_weight * p[self.tie], p)
            values = {n: p[i] for i, n in enumerate(self.free)}
        values.update({n: self.fixed_values[i] for i, n in enumerate(self.fixed)})
        return values

    def values(self, x) -> dict[str, float]:
        """`physical` in numpy floats (no JAX dispatch: for summaries after a fit)."""
        a = [np.asarray(v) for v in (self.scale, self.center, self.low, self.high)]
        p = np.array(
            [
                float(_forward(k, np.float64(x[i]), *(float(v[i]) for v in a), xp=np))
                for i, k in enumerate(self.kinds)
            ]
        )
        if p.size:
            held = np.asarray(self.held) > 0
            tied = (
                np.asarray(self.held_value) + np.asarray(self.tie_weight) * p[np.asarray(self.tie)]
            )
            p = np.where(held, tied, p)
        out = {n: float(p[i]) for i, n in enumerate(self.free)}
        fixed = np.asarray(self.fixed_values)
        out.update({n: float(fixed[i]) for i, n in enumerate(self.fixed)})
        return out

    def internal(self, values: Mapping[str, float]) -> np.ndarray:
        """The unconstrained vector of physical `values` [free]."""
        a = [np.asarray(v) for v in (self.scale, self.center, self.low, self.high)]
        held = np.asarray(self.held) > 0
        return np.array(
            [
                0.0 if held[i] else _inverse(k, float(values[n]), *(float(v[i]) for v in a))
                for i, (n, k) in enumerate(zip(self.free, self.kinds, strict=True))
            ]
        )

    def jacobian(self, x) -> np.ndarray:
        """dp/dx of the free parameters, the diagonal of the transform's Jacobian [free]."""
        x = np.asarray(x, dtype=np.float64)
        out = np.empty(len(self.free))
        a = [np.asarray(v) for v in (self.scale, self.center, self.low, self.high)]
        for i, kind in enumerate(self.kinds):
            scale, _, low, high = (float(v[i]) for v in a)
            out[i] = _slope(kind, float(x[i]), scale, low, high)
        return np.where(np.asarray(self.held) > 0, 0.0, out)  # a tie's slope is off-diagonal


def _slope(kind: str, x: float, scale: float, low: float, high: float) -> float:
    """d_forward/dx of one transform (numpy: no JAX dispatch for a handful of scalars)."""
    sigmoid = 0.5 * (1.0 + math.tanh(0.5 * x))
    if kind == "log":
        return scale * math.exp(x) if abs(x) < 40.0 else 0.0
    if kind == "softplus":
        return scale * sigmoid / _LOG2
    if kind == "linear":
        return scale
    return (high - low) * sigmoid * (1.0 - sigmoid)


def parameterise(
    names: tuple[str, ...],
    start: Mapping[str, float],
    *,
    fix: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    always_fixed: Mapping[str, float] | None = None,
) -> Parameterisation:
    """Free every name in `names` not fixed; `start` gives the initial values."""
    fix = dict(fix or {})
    bounds = dict(bounds or {})
    for name in list(fix) + list(bounds):
        if name not in PARAMETER_NAMES:
            raise InputError(f"unknown parameter {name!r} (known: {', '.join(PARAMETER_NAMES)})")
    for name, (lo, hi) in bounds.items():
        if not lo < hi:
            raise InputError(f"bounds {name}={lo}:{hi}: LO must be below HI", parameter="bounds")
        if name in fix:
            raise InputError(f"parameter {name!r} is both fixed and bounded")
    fixed = dict(always_fixed or {})
    fixed.update(fix)
    free = tuple(n for n in names if n not in fixed)
    kinds, scale, center, low, high = [], [], [], [], []
    for n in free:
        lo, hi = bounds.get(n, (0.0, 0.0))
        kind, s, c = _kind_and_scale(n, float(start[n]), bounds.get(n))
        kinds.append(kind)
        scale.append(s)
        center.append(c)
        low.append(lo)
        high.append(hi)
    names_fixed = tuple(sorted(fixed))
    k = len(free)
    return Parameterisation(
        free,
        tuple(kinds),
        names_fixed,
        *(jnp.asarray(np.array(v, dtype=np.float64)) for v in (scale, center, low, high)),
        jnp.asarray(np.array([fixed[n] for n in names_fixed], dtype=np.float64)),
        *_unheld(k),
    )


def _unheld(k: int) -> tuple:
    """The mask leaves of `k` coordinates none of which is held."""
    zeros = jnp.asarray(np.zeros(k))
    return zeros, zeros, jnp.asarray(np.arange(k)), zeros  # the dtypes `embed`'s are


def embed(
    param: Parameterisation,
    names: tuple[str, ...],
    held: Mapping[str, float | str],
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> tuple[Parameterisation, np.ndarray]:
    """`param` inside the parameterisation of a richer model's `names`: the names `param` does
    not free are held, each at a value, or (a string) equal to one of param's free parameters.

    Returns the richer parameterisation and where param's free coordinates sit in its x [k].
    Each shared coordinate keeps param's transform and scale, so an x of param, its held
    coordinates inserted (at any value: they are inert), is the same point.
    """
    bounds = dict(bounds or {})
    free = tuple(n for n in names if n not in param.fixed)
    extra = [n for n in free if n not in param.free]
    if set(param.free) - set(free) or set(extra) != set(held):
        raise ValueError(
            f"cannot embed {param.free} in {free} holding {tuple(held)}: the names must be "
            "the richer model's less the held ones"
        )
    a = [np.asarray(v) for v in (param.scale, param.center, param.low, param.high)]
    kinds, arrays = [], [[], [], [], [], [], [], [], []]
    for i, n in enumerate(free):
        if n in param.free:
            j = param.free.index(n)
            kinds.append(param.kinds[j])
            row = [*(float(v[j]) for v in a), 0.0, 0.0, i, 0.0]
        else:
            lo, hi = bounds.get(n, (0.0, 0.0))
            kinds.append(_kind_and_scale(n, 1.0, bounds.get(n))[0])
            h = held[n]
            tie = (free.index(h), 1.0, 0.0) if isinstance(h, str) else (i, 0.0, float(h))
            if isinstance(h, str) and h not in param.free:
                raise ValueError(f"{n} is tied to {h!r}, which is not free")
            row = [1.0, 0.0, lo, hi, 1.0, tie[2], tie[0], tie[1]]
        for column, value in zip(arrays, row, strict=True):
            column.append(value)
    f64 = lambda v: jnp.asarray(np.array(v, dtype=np.float64))  # noqa: E731
    host = Parameterisation(
        free, tuple(kinds), param.fixed, *(f64(v) for v in arrays[:4]), param.fixed_values,
        f64(arrays[4]), f64(arrays[5]), jnp.asarray(np.array(arrays[6], dtype=int)),
        f64(arrays[7]),
    )  # fmt: skip
    return host, np.array([free.index(n) for n in param.free], dtype=int)


def check_physical(fix: Mapping[str, float], bounds: Mapping[str, tuple[float, float]]) -> None:
    """`InputError`, naming the option and parameter, for a fixed value or a bound that no
    joint can have: an unknown name, NaN or inf, a negative inertia, damping or friction (or a
    zero where it must be > 0, as the model file's rules), LO >= HI, a bound both fixed."""
    check_values(fix, "fix")
    for name, (lo, hi) in bounds.items():
        _known(name, "bounds")
        option = f"bounds {name}={lo:g}:{hi:g}"
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise InputError(f"{option}: LO and HI must be finite", parameter="bounds")
        if not lo < hi:
            raise InputError(f"{option}: LO must be below HI", parameter="bounds")
        if name in fix:
            raise InputError(
                f"{option}: parameter {name!r} is both fixed and bounded", parameter="bounds"
            )
        if (name in _MODEL_POSITIVE or name in _MODEL_NONNEGATIVE) and lo < 0:
            sign = "> 0" if name in _MODEL_POSITIVE else ">= 0"
            raise InputError(
                f"{option}: {name} must be {sign}, so LO must be >= 0", parameter="bounds"
            )


def check_values(values: Mapping[str, float], parameter: str) -> None:
    """`InputError` naming `parameter` ("fix", "start") and the name for a value no joint can
    have: an unknown name, NaN or inf, a negative inertia, damping or friction."""
    for name, value in values.items():
        _known(name, parameter)
        try:
            _check_value(name, value, None)
        except InputError as e:
            raise InputError(f"{parameter} {name}={value:g}: {e}", parameter=parameter) from None


def _known(name: str, option: str) -> None:
    if name not in PARAMETER_NAMES:
        raise InputError(
            f"{option} {name}: unknown parameter {name!r} (known: {', '.join(PARAMETER_NAMES)})",
            parameter=option,
        )
