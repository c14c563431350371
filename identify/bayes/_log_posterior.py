"""The log-posterior the MCMC samples: one jitted, vmapped JAX function of all walkers.

The sampled vector is theta = [x, z, u]:

- x [free]: the free physical parameters in the unconstrained coordinates of the least-squares
  fit (`identify._parameters`: log, softplus, linear or logistic transforms);
- z [nuisance]: the per-trial nuisance terms of the output-error fit (segment start states,
  sensor offsets), sampled jointly so the parameters' uncertainty includes theirs; or, when
  there are many (short multiple-shooting segments: 2 per segment), not part of theta but a
  function of x: `profiled`, z(x) = z* + S (x - x*), the least-squares re-solve of z for the
  given parameters linearised at the optimum (S = -(Jz^T Jz)^-1 Jz^T Jx), which in the
  Gauss-Newton approximation gives the marginal posterior of x (the Schur complement of the
  nuisance block) at no extra simulation; or `held` at z* (S = 0), the conditional posterior,
  narrower;
- u [channels]: the log of each channel's noise scale, sigma_c = noise_c exp(u_c), with noise_c
  the least-squares fit's estimate of the sensor noise (rad or m). A channel is the measured
  position of one trial.

    log p(theta | y) = sum_c sum_{i in c} [log f(r_i / e^{u_c}) - u_c]      (likelihood)
                       - 1/2 sum_c sum_{j in c} (g_j / s_c)^2              (continuity)
                       + log prior(p(x), sigma) + log |dp/dx| + sum_c log sigma_c

with r_i = (simulated - measured) / noise_c the least-squares residuals, f the standard normal or
Student-t density, and g_j the multiple-shooting continuity gaps (a soft constraint that ties
segment ends to the next segment's start, not data). The gaps keep the weight the fit gives them
relative to the data: they are divided by s_c = exp(u*_c), the channel's residual RMS (in noise
units) at the least-squares optimum, so that at u = u* the log-likelihood is the least-squares
cost over the residual variance and its mode in x is the least-squares optimum. Unscaled, they
were weighed as if the residuals were at the sensor noise: with residuals 30 times the noise
(model error), the continuity term outweighed the data 250 to 1 and the chain left the optimum
for parameters that join the segments at the cost of fitting nothing (issue 14). They bring no
log s term: they are not observations, so the noise scale is the data's. The prior is of the
physical values (`identify.bayes._priors`); the Jacobian terms make it one in theta.

Autocorrelated residuals (model error, encoder quantisation) make the white-noise likelihood
far too sharp. With `adjust` = C the likelihood is evaluated at x* + C (x - x*) (Ribatet,
Cooley and Davison 2012, the curvature adjustment of a misspecified likelihood): with
C = A^1/2 B^-1/2, A the Gauss-Newton and B the HAC covariance of x at the optimum, the
posterior covariance of x becomes B in the Gaussian approximation, so the intervals agree with
the least-squares fit's robust ones; for white residuals B = A and C = I (B is floored at A:
the adjustment only widens). The prior is evaluated at x itself.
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

from .._parameters import Parameterisation
from ..lsq._output_error import Layout, TrialProblem, joint_of, trial_residuals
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
    unroll: int = eqx.field(static=True, default=1)  # `diffsim.loop_unroll` of the batch

    def __call__(self, values: dict, z: Float[Array, " nuisance"]):
        joint = joint_of(values, self.layout)
        data, gaps, start = [], [], 0
        for problem, size in zip(self.problems, self.layout.sizes, strict=True):
            part = z[start : start + size]
            r = trial_residuals(joint, part, problem, self.layout.substeps, self.unroll)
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

    def gap_channels(self) -> np.ndarray:
        """The channel index of each continuity gap [m]."""
        return np.concatenate(
            [np.full(2 * (p.segments - 1), c) for c, p in enumerate(self.problems)]
            + [np.zeros(0, dtype=int)]
        )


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
    held: Float[Array, " nuisance"] | None  # z* when z is not sampled
    noise_family: str = eqx.field(static=True, default="gaussian")
    dof: float = eqx.field(static=True, default=5.0)
    profile: Float[Array, "nuisance free"] | None = None  # S of z(x) = z* + S (x - x*)
    anchor: Float[Array, " free"] | None = None  # x*, the optimum S and C are taken about
    adjust: Float[Array, "free free"] | None = None  # C of the curvature adjustment
    gap_channel: Int[Array, " m"] | None = None  # channel of each continuity gap
    gap_scale: Float[Array, " channels"] | None = None  # s_c = exp(u*_c) dividing the gaps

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
        """(x, z, u); z is z(x) (profiled) or z* (held) when it is not sampled."""
        k, m = self.free_size, self.nuisance_size
        return theta[:k], self._nuisance(theta[:k], theta[k : k + m]), theta[k + m :]

    def _nuisance(self, x, sampled):
        if self.held is None:
            return sampled
        if self.profile is None:
            return self.held
        return self.held + self.profile @ (x - self.anchor)

    def likelihood_point(self, theta: Float[Array, " theta"]):
        """(physical values, z) where the likelihood of theta is evaluated: x itself, or
        x* + C (x - x*) under the curvature adjustment, with its z."""
        k, m = self.free_size, self.nuisance_size
        x = theta[:k]
        if self.adjust is not None:
            x = self.anchor + self.adjust @ (x - self.anchor)
        return self.param.physical(x), self._nuisance(x, theta[k : k + m])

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
        x, _, u = self.split(theta)
        data, gaps = self.residuals(*self.likelihood_point(theta))
        scale = jnp.exp(u)[self.channel]
        log_f = _log_noise_density(self.noise_family, self.dof, data / scale)
        likelihood = jnp.sum(self.mask * (log_f - jnp.log(scale))) - 0.5 * jnp.sum(
            self.scaled_gaps(gaps) ** 2
        )
        total = likelihood + self.log_prior(theta)
        return jnp.where(jnp.isfinite(total), total, -jnp.inf)

    def log_prior(self, theta: Float[Array, " theta"]) -> Float[Array, ""]:
        """The prior's log-density in theta: of the physical values, with the Jacobians."""
        x = theta[: self.free_size]
        sampled = self.physical(theta)
        # log sigma_c = log noise_c + u_c: the Jacobian of sigma in u is sigma.
        return (
            self.prior(sampled)
            + self._log_jacobian(x)
            + jnp.sum(jnp.log(sampled[-self.channels :]))
        )

    def scaled_gaps(self, gaps: Float[Array, " m"]) -> Float[Array, " m"]:
        """The continuity gaps over their channel's s_c (as the fit weighs them)."""
        if self.gap_scale is None or self.gap_channel is None:
            return gaps
        return gaps / self.gap_scale[self.gap_channel]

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
    *,
    profile: np.ndarray | None = None,
    anchor: np.ndarray | None = None,
    adjust: np.ndarray | None = None,
    gap_scale: np.ndarray | None = None,
) -> LogPosterior:
    """Assemble the log-posterior of an output-error problem; with `held` (the nuisance
    values z*) the nuisance is not sampled, and with `profile` S it follows z* + S (x - x*),
    x* = `anchor`; `adjust` C evaluates the likelihood at x* + C (x - x*); `gap_scale` [channels]
    divides each channel's continuity gaps (s_c, the residual RMS at the optimum)."""
    channel, mask, noise = residuals.channels()
    gap_channel = residuals.gap_channels() if hasattr(residuals, "gap_channels") else None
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
        None if profile is None else jnp.asarray(profile),
        None if anchor is None else jnp.asarray(anchor),
        None if adjust is None else jnp.asarray(adjust),
        None if gap_channel is None else jnp.asarray(gap_channel),
        None if gap_scale is None else jnp.asarray(gap_scale),
    )


@eqx.filter_jit
def _scaled_jacobian(posterior: LogPosterior, theta):
    k, m = posterior.free_size, posterior.nuisance_size
    _, _, u = posterior.split(theta)
    scale = jnp.exp(u)[posterior.channel]

    def scaled(xz):
        data, gaps = posterior.residuals(*posterior.likelihood_point(jnp.concatenate([xz, u])))
        return jnp.concatenate([data * posterior.mask / scale, posterior.scaled_gaps(gaps)])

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


def nuisance_profile(posterior: LogPosterior, theta: np.ndarray) -> np.ndarray:
    """S [nuisance, free] of the linearised least-squares re-solve z(x) = z* + S (x - x*), at
    `theta` = [x*, z*, u] of a posterior that samples the nuisance: S = -(Jz^T Jz)^-1 Jz^T Jx
    of the residuals scaled by each channel's sigma and the continuity gaps."""
    k, m = posterior.free_size, posterior.nuisance_size
    jac = np.asarray(_scaled_jacobian(posterior, jnp.asarray(theta)))
    return -np.linalg.lstsq(jac[:, k : k + m], jac[:, :k], rcond=None)[0]


def curvature_adjustment(plain: np.ndarray, robust: np.ndarray) -> np.ndarray:
    """C = A^1/2 B^-1/2 [free, free]: the likelihood at x* + C (x - x*) has covariance
    C^-1 A C^-T = B where it had A (A: Gauss-Newton, B: robust covariance, same coordinates).

    B is first floored at A in every direction (the eigenvalues of A^-1/2 B A^-1/2 at 1):
    autocorrelation widens intervals; a robust estimate below the white-noise one is the
    estimator's noise (on white synthetic data the HAC comes out 20-40 % narrower), not
    information, so the adjustment only ever widens."""

    def root(cov, power):
        w, v = np.linalg.eigh(0.5 * (cov + cov.T))
        w = np.maximum(w, 1e-12 * max(float(w.max()), 1e-300))
        return (v * w**power) @ v.T

    half, inverse_half = root(plain, 0.5), root(plain, -0.5)
    w, v = np.linalg.eigh(inverse_half @ robust @ inverse_half)
    floored = half @ ((v * np.maximum(w, 1.0)) @ v.T) @ half
    return half @ root(floored, -0.5)
