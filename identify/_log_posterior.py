"""The log-posterior the MCMC samples: one jitted, vmapped JAX function of all walkers.

The sampled vector is theta = [x, z, u]:

- x [free]: the free physical parameters in the unconstrained coordinates of the least-squares
  fit (`identify._parameters`: log, softplus, linear or logistic transforms);
- z [nuisance]: the per-trial nuisance terms of the output-error fit (segment start states,
  sensor offsets), sampled jointly so the parameters' uncertainty includes theirs; or, when
  there are many (short multiple-shooting segments: 2 per segment), held at their
  least-squares values (`held`): the posterior is then conditional on them, and z is not part
  of theta;
- u [channels]: the log of each channel's noise scale, sigma_c = noise_c exp(u_c), with noise_c
  the least-squares fit's estimate of the sensor noise (rad or m). A channel is the measured
  position of one trial.

    log p(theta | y) = sum_c sum_{i in c} [log f(r_i / e^{u_c}) - u_c]      (likelihood)
                       - 1/2 sum_j g_j^2                                   (continuity)
                       + log prior(p(x), sigma) + log |dp/dx| + sum_c log sigma_c

with r_i = (simulated - measured) / noise_c the least-squares residuals, f the standard normal or
Student-t density, and g_j the multiple-shooting continuity gaps, kept as the fit weighs them
(a soft constraint that ties segment ends to the next segment's start, not data). The prior is
of the physical values (`identify._priors`); the Jacobian terms make it one in theta.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.special as jsp
import numpy as np
from jaxtyping import Array, Float, Int

from ._output_error import Layout, TrialProblem, joint_of, trial_residuals
from ._parameters import Parameterisation
from ._priors import NOISE_PREFIX, Likelihood, Prior


@dataclasses.dataclass(frozen=True)
class FitProblem:
    """The output-error optimum a posterior starts from (kept by `identify` in `ModelFit`)."""

    param: Parameterisation
    problems: tuple[TrialProblem, ...]
    layout: Layout
    x: np.ndarray  # the unconstrained optimum [free + nuisance]


class OutputErrorResiduals(eqx.Module):
    """(physical values, nuisance) -> (data residuals [n], continuity gaps [m]) of the trials."""

    problems: tuple[TrialProblem, ...]
    layout: Layout = eqx.field(static=True)

    def __call__(self, values: dict, z: Float[Array, " nuisance"]):
        joint = joint_of(values, self.layout)
        data, gaps, start = [], [], 0
        for problem, size in zip(self.problems, self.layout.sizes, strict=True):
            r = trial_residuals(joint, z[start : start + size], problem, self.layout.substeps)
            n = problem.measured.size
            data.append(r[:n])
            gaps.append(r[n:])
            start += size
        return jnp.concatenate(data), jnp.concatenate(gaps)

    def channels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Channel index and mask of each data residual, and each channel's noise std."""
        index, mask, noise = [], [], []
        for c, problem in enumerate(self.problems):
            w = np.asarray(problem.weight).ravel()
            index.append(np.full(w.size, c))
            mask.append((w > 0).astype(np.float64))
            noise.append(float(problem.noise))
        return np.concatenate(index), np.concatenate(mask), np.array(noise)


def _log_noise_density(noise: str, dof: float, z):
    """log f(z) of a standardised residual."""
    if noise == "gaussian":
        return -0.5 * z**2 - 0.5 * math.log(2 * math.pi)
    constant = jsp.gammaln((dof + 1) / 2) - jsp.gammaln(dof / 2) - 0.5 * math.log(dof * math.pi)
    return constant - 0.5 * (dof + 1) * jnp.log1p(z**2 / dof)


class LogPosterior(eqx.Module):
    """log p(theta | data) up to a constant; `batched` evaluates many thetas in one call."""

    param: Parameterisation
    residuals: eqx.Module  # (values: dict, z) -> (data [n], gaps [m])
    channel: Int[Array, " n"]
    mask: Float[Array, " n"]
    noise: Float[Array, " channels"]
    prior: Prior  # of [free physical parameters..., sigma of each channel]
    nuisance_size: int = eqx.field(static=True)  # sampled nuisance terms (0 when held)
    held: Float[Array, " nuisance"] | None
    noise_family: str = eqx.field(static=True, default="gaussian")
    dof: float = eqx.field(static=True, default=5.0)

    @property
    def free_size(self) -> int:
        return len(self.param.free)

    @property
    def channels(self) -> int:
        return int(self.noise.shape[0])

    @property
    def size(self) -> int:
        return self.free_size + self.nuisance_size + self.channels

    def split(self, theta: Float[Array, " theta"]):
        """(x, z, u); z is the held nuisance when it is not sampled."""
        k, m = self.free_size, self.nuisance_size
        z = self.held if self.held is not None else theta[k : k + m]
        return theta[:k], z, theta[k + m :]

    def physical(self, theta: Float[Array, " theta"]) -> Float[Array, " sampled"]:
        """The free physical parameters then each channel's noise std, SI units."""
        x, _, u = self.split(theta)
        values = self.param.physical(x)
        free = [values[n] for n in self.param.free]
        return jnp.concatenate([jnp.stack(free) if free else jnp.zeros(0), self.noise * jnp.exp(u)])

    def _log_jacobian(self, x):
        if not self.param.free:
            return jnp.zeros(())

        def free(x):
            values = self.param.physical(x)
            return jnp.stack([values[n] for n in self.param.free])

        # Each p_i depends on x_i only, so a JVP with ones gives the Jacobian's diagonal.
        _, slope = jax.jvp(free, (x,), (jnp.ones_like(x),))
        return jnp.sum(jnp.log(jnp.abs(slope)))

    def __call__(self, theta: Float[Array, " theta"]) -> Float[Array, ""]:
        x, z, u = self.split(theta)
        values = self.param.physical(x)
        data, gaps = self.residuals(values, z)
        scale = jnp.exp(u)[self.channel]
        log_f = _log_noise_density(self.noise_family, self.dof, data / scale)
        likelihood = jnp.sum(self.mask * (log_f - jnp.log(scale))) - 0.5 * jnp.sum(gaps**2)
        sampled = self.physical(theta)
        # log sigma_c = log noise_c + u_c: the Jacobian of sigma in u is sigma.
        log_prior = (
            self.prior(sampled)
            + self._log_jacobian(x)
            + jnp.sum(jnp.log(sampled[-self.channels :]))
        )
        total = likelihood + log_prior
        return jnp.where(jnp.isfinite(total), total, -jnp.inf)

    def batched(self, thetas: Float[Array, "walkers theta"]) -> Float[Array, " walkers"]:
        return _batched(self, thetas)


@eqx.filter_jit
def _batched(posterior: LogPosterior, thetas):
    return jax.vmap(posterior)(thetas)


def sampled_names(param: Parameterisation, channel_names) -> tuple[str, ...]:
    """Names of `LogPosterior.physical`: the free parameters, then `noise_std.TRIAL`."""
    return tuple(param.free) + tuple(NOISE_PREFIX + n for n in channel_names)


def log_posterior(
    param: Parameterisation,
    residuals: OutputErrorResiduals,
    prior: Prior,
    likelihood: Likelihood,
    nuisance_size: int,
    held: np.ndarray | None = None,
) -> LogPosterior:
    """Assemble the log-posterior of an output-error problem; with `held` (the nuisance
    values) the nuisance is not sampled."""
    channel, mask, noise = residuals.channels()
    return LogPosterior(
        param,
        residuals,
        jnp.asarray(channel),
        jnp.asarray(mask),
        jnp.asarray(noise),
        prior,
        0 if held is not None else nuisance_size,
        None if held is None else jnp.asarray(held),
        likelihood.noise,
        likelihood.dof,
    )


@eqx.filter_jit
def _scaled_jacobian(posterior: LogPosterior, theta):
    k, m = posterior.free_size, posterior.nuisance_size
    _, _, u = posterior.split(theta)
    scale = jnp.exp(u)[posterior.channel]

    def scaled(xz):
        x, z, _ = posterior.split(jnp.concatenate([xz, u]))
        data, gaps = posterior.residuals(posterior.param.physical(x), z)
        return jnp.concatenate([data * posterior.mask / scale, gaps])

    return jax.jacfwd(scaled)(theta[: k + m])


@eqx.filter_jit
def physical_batch(posterior: LogPosterior, thetas):
    """`LogPosterior.physical` of many thetas [n, theta] -> [n, sampled]."""
    return jax.vmap(posterior.physical)(thetas)


def laplace(posterior: LogPosterior, theta: np.ndarray) -> np.ndarray:
    """A Gauss-Newton covariance of theta at `theta` [theta, theta] (for the walkers' start).

    From the Jacobian of the residuals scaled by each channel's sigma (and the continuity
    gaps); each log noise scale gets its Gaussian variance 1 / (2 n_c).
    """
    k, m = posterior.free_size, posterior.nuisance_size
    jac = np.asarray(_scaled_jacobian(posterior, jnp.asarray(theta)))
    fisher = jac.T @ jac
    counts = np.bincount(np.asarray(posterior.channel), weights=np.asarray(posterior.mask))
    cov = np.zeros((posterior.size, posterior.size))
    cov[: k + m, : k + m] = _stable_inverse(fisher)
    cov[k + m :, k + m :] = np.diag(1.0 / (2.0 * np.maximum(counts, 1.0)))
    return cov


def _stable_inverse(fisher: np.ndarray) -> np.ndarray:
    """The inverse, with weak directions capped (a start must not be flung far away)."""
    if fisher.size == 0:
        return fisher
    w, v = np.linalg.eigh(0.5 * (fisher + fisher.T))
    floor = max(float(w.max()), 1.0) * 1e-10
    return (v / np.maximum(w, floor)) @ v.T


def batch_function(posterior: LogPosterior, batch: int) -> Callable[[np.ndarray], np.ndarray]:
    """A numpy [walkers, theta] -> [walkers] function for emcee's `vectorize=True`, evaluated in
    chunks of `batch` rows (padded), so the ensemble's start and its half-ensemble moves share
    one compiled shape."""

    def log_prob(thetas: np.ndarray) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
        out = []
        for start in range(0, len(thetas), batch):
            chunk = thetas[start : start + batch]
            pad = batch - len(chunk)
            if pad:
                chunk = np.concatenate([chunk, np.repeat(chunk[-1:], pad, axis=0)])
            out.append(np.asarray(posterior.batched(jnp.asarray(chunk)))[: batch - pad])
        return np.concatenate(out)

    return log_prob
