"""Priors of the posterior: physically sensible defaults, overridable in a small TOML file.

Every sampled quantity has a prior on its physical value p (SI units):

    positive terms (inertia, stribeck_velocity, bristle_stiffness, gravity)
        log-uniform over three decades either side of the least-squares value;
    non-negative terms (damping, coulomb, static, bristle_damping)
        uniform on [0, 1000 max(value, 10 std)] (positivity, otherwise flat);
    signed terms (offset)
        uniform over the least-squares value +- 1000 max(|value|, 10 std);
    gravity_angle
        uniform on [-pi, pi];
    a parameter bounded by `--bounds NAME=LO:HI`
        uniform on [LO, HI];
    the noise standard deviation of each channel (`noise_std.TRIAL`, rad or m)
        log-uniform over three decades either side of the estimated sensor noise.

A PRIORS.toml replaces any of them and chooses the noise distribution:

    [likelihood]
    noise = "student-t"      # or "gaussian" (the default)
    dof = 5                  # Student-t degrees of freedom
    residuals = "white"      # or "autocorrelated" (the default): adjust the likelihood's
                             # curvature to the fit's robust (HAC) covariance

    [inertia]
    distribution = "log-normal"
    median = 0.07            # kg m^2
    sigma = 0.5              # of log(inertia)

    [damping]
    distribution = "uniform"
    low = 0.0
    high = 2.0

    ["noise_std.chirp"]      # or [noise_std] for every channel
    distribution = "log-uniform"
    low = 1e-5
    high = 1e-2

Distributions and their keys: uniform (low, high), log-uniform (low, high), normal (mean, std),
log-normal (median, sigma), half-normal (std). Densities are of the physical value; the sampler
adds the Jacobian of its unconstrained coordinates (`identify.bayes._log_posterior`).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from diffsim import InputError
from diffsim._errors import found
from diffsim.documents.posterior import NOISE_PREFIX

DISTRIBUTIONS: dict[str, tuple[str, str]] = {
    "uniform": ("low", "high"),
    "log-uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "log-normal": ("median", "sigma"),
    "half-normal": ("std", ""),
}
NOISE_FAMILIES = ("gaussian", "student-t")
RESIDUALS = ("autocorrelated", "white")

_POSITIVE = ("inertia", "stribeck_velocity", "bristle_stiffness", "gravity")
_DECADES = 3.0
_WIDTH = 1000.0


@dataclasses.dataclass(frozen=True)
class PriorSpec:
    """One prior: a distribution name and its two numbers (the second unused by half-normal)."""

    distribution: str
    a: float
    b: float = 0.0

    def contains(self, value: float) -> bool:
        """Whether `value` lies in the support."""
        if self.distribution in ("uniform", "log-uniform"):
            return self.a <= value <= self.b
        if self.distribution in ("log-normal",):
            return value > 0
        if self.distribution == "half-normal":
            return value >= 0
        return math.isfinite(value)

    def describe(self) -> str:
        keys = DISTRIBUTIONS[self.distribution]
        args = ", ".join(f"{k}={v:.4g}" for k, v in zip(keys, (self.a, self.b), strict=True) if k)
        return f"{self.distribution}({args})"

    def as_dict(self) -> dict:
        keys = DISTRIBUTIONS[self.distribution]
        out = {"distribution": self.distribution}
        out.update({k: v for k, v in zip(keys, (self.a, self.b), strict=True) if k})
        return out


@dataclasses.dataclass(frozen=True)
class Likelihood:
    """The noise distribution of the standardised residuals: gaussian or student-t (dof), and
    whether they are taken as white or as autocorrelated (`identify.bayes._log_posterior`)."""

    noise: str = "gaussian"
    dof: float = 5.0
    residuals: str = "autocorrelated"

    def as_dict(self) -> dict:
        out = {"noise": self.noise}
        if self.noise == "student-t":
            out["dof"] = self.dof
        out["residuals"] = self.residuals
        return out


def default_prior(
    name: str, value: float, std: float, bounds: tuple[float, float] | None = None
) -> PriorSpec:
    """The default prior of a parameter at least-squares `value` with standard deviation `std`."""
    if bounds is not None:
        return PriorSpec("uniform", float(bounds[0]), float(bounds[1]))
    if name == "gravity_angle":
        return PriorSpec("uniform", -math.pi, math.pi)
    if name in _POSITIVE or name.startswith(NOISE_PREFIX):
        spread = 10.0**_DECADES
        return PriorSpec("log-uniform", value / spread, value * spread)
    std = std if math.isfinite(std) else 0.0
    width = _WIDTH * max(abs(value), 10 * std, 1e-12)
    if name == "offset":
        return PriorSpec("uniform", value - width, value + width)
    return PriorSpec("uniform", 0.0, width)  # the non-negative friction and damping terms


def default_priors(
    names: Sequence[str],
    values: Mapping[str, float],
    std: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> dict[str, PriorSpec]:
    """Default priors of every name (parameters and `noise_std.TRIAL` scales)."""
    std = std or {}
    bounds = bounds or {}
    return {
        n: default_prior(n, float(values[n]), float(std.get(n, 0.0)), bounds.get(n)) for n in names
    }


def _spec(entry, key: str, path) -> PriorSpec:
    where = f"[{key}]"
    if not isinstance(entry, Mapping):
        raise InputError(f"{where} must be a table with a 'distribution'", path=path)
    distribution = entry.get("distribution")
    if distribution not in DISTRIBUTIONS:
        raise InputError(
            f"{where}: distribution {distribution!r} is not one of {tuple(DISTRIBUTIONS)}",
            path=path,
        )
    keys = [k for k in DISTRIBUTIONS[distribution] if k]
    unknown = sorted(set(entry) - {"distribution", *keys})
    if unknown:
        raise InputError(f"{where}: unknown keys {unknown} for {distribution} ({keys})", path=path)
    numbers = []
    for k in keys:
        v = _number(entry.get(k))
        if v is None:
            raise InputError(
                f"{where}: {k} = {found(entry.get(k))} is not a finite number", path=path
            )
        numbers.append(v)
    spec = PriorSpec(distribution, *numbers)
    _check_spec(spec, where, path)
    return spec


def _number(value) -> float | None:
    """A TOML number as a float, None if it is not one or not finite (a 400-digit integer
    is not: float() of it overflows)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        value = float(value)
    except OverflowError:
        return None
    return value if math.isfinite(value) else None


# Student-t degrees of freedom: below 0.1 the density's tails are past any noise model (and
# its log-density loses all precision: dof = 1e-300 gives NaN); above 1e6 it is the Gaussian.
DOF_RANGE = (0.1, 1e6)


def _check_spec(spec: PriorSpec, where: str, path) -> None:
    d, a, b = spec.distribution, spec.a, spec.b
    if d in ("uniform", "log-uniform") and not a < b:
        raise InputError(f"{where}: low {a:g} must be below high {b:g}", path=path)
    if d == "uniform" and not math.isfinite(b - a):  # its density 1 / (high - low) is 0
        raise InputError(f"{where}: high - low overflows ({a:g} to {b:g})", path=path)
    if d == "log-uniform" and not a > 0:
        raise InputError(f"{where}: a log-uniform prior needs low > 0, got {a:g}", path=path)
    if d == "log-normal" and not a > 0:
        raise InputError(f"{where}: the median of a log-normal must be > 0, got {a:g}", path=path)
    scale = {"normal": b, "log-normal": b, "half-normal": a}.get(d)
    if scale is not None and not scale > 0:
        raise InputError(f"{where}: the spread must be > 0, got {scale:g}", path=path)


def read_priors(path: str | Path) -> tuple[dict[str, PriorSpec], Likelihood | None]:
    """Parse PRIORS.toml: name -> PriorSpec, and the likelihood if the file sets one."""
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError("no such file", path=path) from None
    except IsADirectoryError:
        raise InputError("is a directory; give a PRIORS.toml file", path=path) from None
    except PermissionError:
        raise InputError("cannot be read (permission denied)", path=path) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"not valid TOML ({e})", path=path) from None
    except RecursionError:
        raise InputError("not valid TOML (nested too deeply)", path=path) from None
    likelihood = None
    if "likelihood" in document:
        likelihood = _likelihood(document.pop("likelihood"), path)
    return {key: _spec(entry, key, path) for key, entry in document.items()}, likelihood


def _likelihood(entry, path) -> Likelihood:
    if not isinstance(entry, Mapping) or set(entry) - {"noise", "dof", "residuals"}:
        raise InputError("[likelihood] takes only 'noise', 'dof' and 'residuals'", path=path)
    noise = entry.get("noise", "gaussian")
    if noise not in NOISE_FAMILIES:
        raise InputError(f"[likelihood]: noise {noise!r} is not one of {NOISE_FAMILIES}", path=path)
    dof = _number(entry.get("dof", 5.0))
    if dof is None or not DOF_RANGE[0] <= dof <= DOF_RANGE[1]:
        raise InputError(
            f"[likelihood]: dof = {found(entry.get('dof'))} must be a number from "
            f"{DOF_RANGE[0]:g} to {DOF_RANGE[1]:g}",
            path=path,
        )
    residuals = entry.get("residuals", "autocorrelated")
    if residuals not in RESIDUALS:
        raise InputError(
            f"[likelihood]: residuals {residuals!r} is not one of {RESIDUALS}", path=path
        )
    return Likelihood(noise, float(dof), residuals)


def merge_priors(
    defaults: Mapping[str, PriorSpec],
    overrides: Mapping[str, PriorSpec],
    values: Mapping[str, float],
    *,
    path=None,
) -> dict[str, PriorSpec]:
    """Defaults replaced by the file's entries (`noise_std` applies to every channel).

    `InputError` for a name that is not sampled, or a prior that excludes the least-squares
    value (the chain starts there).
    """
    merged = dict(defaults)
    for key, spec in overrides.items():
        targets = (
            [n for n in defaults if n.startswith(NOISE_PREFIX)] if key == "noise_std" else [key]
        )
        if key != "noise_std" and key not in defaults:
            raise InputError(
                f"[{key}] is not a sampled parameter (sampled: {', '.join(defaults)})", path=path
            )
        for name in targets:
            if not spec.contains(float(values[name])):
                raise InputError(
                    f"[{key}]: the prior {spec.describe()} excludes the least-squares value "
                    f"{name} = {values[name]:.6g}, where the chain starts",
                    path=path,
                )
            merged[name] = spec
    return merged


class Prior(eqx.Module):
    """The joint prior log-density of a vector of physical values (independent terms).

    Distribution names are static; their numbers are array leaves.
    """

    distributions: tuple[str, ...] = eqx.field(static=True)
    a: Float[Array, " p"]
    b: Float[Array, " p"]

    def __call__(self, values: Float[Array, " p"]) -> Float[Array, ""]:
        """log p(values), -inf outside the support; normalised, so priors can be compared."""
        total = jnp.zeros((), dtype=values.dtype)
        for i, d in enumerate(self.distributions):
            total = total + _log_density(d, values[i], self.a[i], self.b[i])
        return total


def prior(specs: Sequence[PriorSpec]) -> Prior:
    """A `Prior` of the specs in order."""
    return Prior(
        tuple(s.distribution for s in specs),
        jnp.asarray(np.array([s.a for s in specs], dtype=np.float64)),
        jnp.asarray(np.array([s.b for s in specs], dtype=np.float64)),
    )


_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def _log_density(distribution: str, p, a, b):
    if distribution == "uniform":
        inside = (p >= a) & (p <= b)
        return jnp.where(inside, -jnp.log(b - a), -jnp.inf)
    if distribution == "log-uniform":
        inside = (p >= a) & (p <= b)
        safe = jnp.where(inside, p, a)
        return jnp.where(inside, -jnp.log(safe) - jnp.log(jnp.log(b / a)), -jnp.inf)
    if distribution == "normal":
        return -0.5 * ((p - a) / b) ** 2 - jnp.log(b) - _HALF_LOG_2PI
    if distribution == "log-normal":
        safe = jnp.where(p > 0, p, 1.0)
        z = (jnp.log(safe) - jnp.log(a)) / b
        return jnp.where(p > 0, -0.5 * z**2 - jnp.log(b * safe) - _HALF_LOG_2PI, -jnp.inf)
    if distribution == "half-normal":
        return jnp.where(
            p >= 0, -0.5 * (p / a) ** 2 - jnp.log(a) + math.log(2) - _HALF_LOG_2PI, -jnp.inf
        )
    raise ValueError(f"unknown distribution {distribution!r}")
