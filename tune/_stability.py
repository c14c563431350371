"""Coupled stability of a sampled PD joint against a compliant human (Elery Appendix B).

The plant is the joint's inertia I and damping b coupled to the human, modelled as a spring
K_h with an optional damper B_h:

    I ddq + (b + B_h) dq + K_h q = u,

held by a zero-order hold over each controller tick T and discretised exactly through the
matrix exponential of the augmented state [q, dq, u], so P(z) = (n1 z + n0) / (z^2 + a1 z + a0).
The discrete PD is C(z) = K_p + K_d (1 - z^-1) / T (backward-difference velocity, as
`diffsim.controllers.PD`), and d samples of input delay add z^-d. The closed loop is stable
iff every root of

    z^{d+1} (z^2 + a1 z + a0) + ((K_p + K_d / T) z - K_d / T) (n1 z + n0) = 0

lies inside the unit circle; roots are eigenvalues of the companion matrix, so everything
here is `jit`- and `vmap`-able over gains, human stiffnesses and parameter samples.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

# Taylor order and squarings of `expm`: after scaling to an L1 norm <= 1/2 the truncation error
# is below 0.5^19 / 19! ~ 1e-23, far under double rounding; 2^40 covers any norm a joint
# and tick give (|K_h T / I| of 1e4 N m/rad over 1 g at 1 ms is 1e4).
TAYLOR_ORDER, MAX_SQUARINGS, SCALED_NORM = 18, 40, 0.5


@jax.jit  # one program for the eager callers too (the phase margin's plant, per check)
def expm(a: Float[Array, "n n"]) -> Float[Array, "n n"]:
    """e^a by scaling, a Taylor polynomial and squaring (Horner, fixed order).

    Not `jax.scipy.linalg.expm`: its Pade selection (orders 3 to 13, an LU solve, branches)
    compiles in 0.94 CPU s against this one's 0.64 (3x3, best of 3, one pinned core), and the
    tuner's constraints trace one per human stiffness in every program (start, step, checks);
    this one is a few 3x3 products, closer to scipy's expm than jax's (tests/test_stability.py).
    Its squaring loop has a fixed trip count, so it stays reverse-differentiable.
    """
    norm = jnp.max(jnp.sum(jnp.abs(a), axis=0))
    squarings = jnp.clip(jnp.ceil(jnp.log2(norm / SCALED_NORM)), 0, MAX_SQUARINGS)
    x = a / 2.0**squarings
    eye = jnp.eye(a.shape[0], dtype=a.dtype)
    r = eye
    for k in range(TAYLOR_ORDER, 0, -1):
        r = eye + (x @ r) / k
    return jax.lax.fori_loop(0, MAX_SQUARINGS, lambda i, r: jnp.where(i < squarings, r @ r, r), r)


def discrete_plant(
    inertia: ArrayLike,
    damping: ArrayLike,
    sample_period: float,
    human_stiffness: ArrayLike = 0.0,
    human_damping: ArrayLike = 0.0,
) -> tuple[Float[Array, 2], Float[Array, 2]]:
    """ZOH-exact P(z) = (n1 z + n0) / (z^2 + a1 z + a0) from torque [N m] to position [rad].

    Returns (numerator [n1, n0], denominator [a1, a0]).
    """
    inertia = jnp.asarray(inertia)
    zero = jnp.zeros_like(inertia)
    one = jnp.ones_like(inertia)
    a = jnp.stack(
        [
            jnp.stack([zero, one, zero]),
            jnp.stack(
                [-human_stiffness / inertia, -(damping + human_damping) / inertia, 1 / inertia]
            ),
            jnp.stack([zero, zero, zero]),
        ]
    )
    e = expm(a * sample_period)
    ad, bd = e[:2, :2], e[:2, 2]
    numerator = jnp.stack([bd[0], ad[0, 1] * bd[1] - ad[1, 1] * bd[0]])
    denominator = jnp.stack([-(ad[0, 0] + ad[1, 1]), ad[0, 0] * ad[1, 1] - ad[0, 1] * ad[1, 0]])
    return numerator, denominator


def characteristic_polynomial(
    kp: ArrayLike,
    kd: ArrayLike,
    inertia: ArrayLike,
    damping: ArrayLike,
    sample_period: float,
    *,
    human_stiffness: ArrayLike = 0.0,
    human_damping: ArrayLike = 0.0,
    delay_samples: int = 0,
    rotation: float = 0.0,
) -> Float[Array, " d+4"]:
    """Coefficients (highest power first) of the closed loop's characteristic polynomial.

    `rotation` psi [rad] multiplies the controller by e^{-j psi} (complex coefficients): the
    loop stays stable for every psi up to its phase margin, which is how the tuner requires one.
    """
    plant = discrete_plant(inertia, damping, sample_period, human_stiffness, human_damping)
    return loop_polynomial(plant, kp, kd, sample_period, delay_samples, rotation)


def loop_polynomial(
    plant: tuple[Float[Array, 2], Float[Array, 2]],
    kp: ArrayLike,
    kd: ArrayLike,
    sample_period: float,
    delay_samples: int = 0,
    rotation: float = 0.0,
) -> Float[Array, " d+4"]:
    """`characteristic_polynomial` from a `discrete_plant` already made: the plant does not
    depend on the gains, so the root tests of several gain sets at one (I, b, K_h) share one
    matrix exponential (each is a large program to compile, and the tuner traces nine)."""
    (n1, n0), (a1, a0) = plant
    c1 = kp + kd / sample_period
    c0 = -kd / sample_period
    zeros = jnp.zeros(delay_samples + 1, dtype=n1.dtype)
    open_part = jnp.concatenate([jnp.stack([jnp.ones_like(a1), a1, a0]), zeros])
    feedback = jnp.stack([c1 * n1, c1 * n0 + c0 * n1, c0 * n0])
    if rotation:
        # Strict promotion: lift to the matching complex dtype explicitly.
        open_part = jax.lax.complex(open_part, jnp.zeros_like(open_part))
        one = jnp.ones_like(feedback[0])
        turn = jax.lax.complex(np.cos(rotation) * one, -np.sin(rotation) * one)
        feedback = jax.lax.complex(feedback, jnp.zeros_like(feedback)) * turn
    return open_part.at[-3:].add(feedback)


def polynomial_radius(p: Array) -> Float[Array, ""]:
    """Largest |root| of the polynomial p (highest power first), as companion eigenvalues."""
    return jnp.max(jnp.abs(_companion_roots(p)))


def _companion_roots(p: Array) -> Array:
    n = p.shape[0] - 1
    companion = jnp.zeros((n, n), dtype=p.dtype)
    companion = companion.at[0, :].set(-p[1:] / p[0])
    companion = companion.at[jnp.arange(1, n), jnp.arange(n - 1)].set(1.0)
    return jnp.linalg.eigvals(companion)


def closed_loop_poles(*args, **kwargs) -> Array:
    """Roots of `characteristic_polynomial` (same arguments), as companion eigenvalues."""
    return _companion_roots(characteristic_polynomial(*args, **kwargs))


def spectral_radius(*args, **kwargs) -> Float[Array, ""]:
    """Largest |z| of the closed-loop poles: < 1 is stable (same arguments)."""
    return jnp.max(jnp.abs(closed_loop_poles(*args, **kwargs)))


def stability_limit(
    kd: ArrayLike,
    inertia: ArrayLike,
    damping: ArrayLike,
    sample_period: float,
    *,
    human_stiffness: ArrayLike = 0.0,
    human_damping: ArrayLike = 0.0,
    delay_samples: int = 0,
    iterations: int = 60,
) -> Float[Array, ""]:
    """The largest K_p [N m/rad] with the loop stable for all of (0, K_p] at this K_d.

    A coarse log-spaced scan from 1e-3 to 1e9 N m/rad brackets the first unstable K_p, then
    bisection refines it (relative accuracy 2^-iterations of the bracket). Zero if even
    K_p = 1e-3 is unstable. `vmap` over any argument.
    """

    def radius(kp):
        return spectral_radius(
            kp,
            kd,
            inertia,
            damping,
            sample_period,
            human_stiffness=human_stiffness,
            human_damping=human_damping,
            delay_samples=delay_samples,
        )

    scan = jnp.logspace(-3, 9, 241)
    unstable = jax.vmap(radius)(scan) >= 1.0
    first = jnp.argmax(unstable)
    hi = scan[first]
    lo = jnp.where(first > 0, scan[jnp.maximum(first - 1, 0)], 0.0)

    def bisect(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        stable = radius(mid) < 1.0
        return jnp.where(stable, mid, lo), jnp.where(stable, hi, mid)

    lo, hi = jax.lax.fori_loop(0, iterations, bisect, (lo, hi))
    never = ~jnp.any(unstable)
    return jnp.where(first == 0, 0.0, jnp.where(never, jnp.inf, lo))


_jit_radius = jax.jit(spectral_radius, static_argnames=("sample_period", "delay_samples"))
stability_limit = jax.jit(
    stability_limit, static_argnames=("sample_period", "delay_samples", "iterations")
)


def stability_region(
    kp: Float[Array, " nkp"],
    kd: Float[Array, " nkd"],
    inertia: ArrayLike,
    damping: ArrayLike,
    sample_period: float,
    *,
    human_stiffness: ArrayLike = 0.0,
    human_damping: ArrayLike = 0.0,
    delay_samples: int = 0,
) -> Float[Array, "nkd nkp"]:
    """Spectral radius over a (K_p, K_d) grid (rows K_d, columns K_p); < 1 is stable."""

    def radius(p, d):
        return spectral_radius(
            p,
            d,
            inertia,
            damping,
            sample_period,
            human_stiffness=human_stiffness,
            human_damping=human_damping,
            delay_samples=delay_samples,
        )

    return jax.vmap(lambda d: jax.vmap(lambda p: radius(p, d))(kp))(kd)


def margins(
    kp: float,
    kd: float,
    inertia: float,
    damping: float,
    sample_period: float,
    *,
    human_stiffness: float = 0.0,
    human_damping: float = 0.0,
    delay_samples: int = 0,
) -> dict[str, float]:
    """Stability margins of the loop L(z) = C(z) z^-d P(z) at one operating point.

    spectral_radius: largest closed-loop |z| (< 1 stable).
    gain_margin: the factor on both gains (K_p, K_d) at which the loop goes unstable, from
        the exact root test by bisection (inf if none up to 1e6; < 1 means unstable now).
    gain_margin_db: 20 log10 of it.
    phase_margin_deg: the smallest |180 deg + arg L| over the gain crossovers |L| = 1 (from a
        dense frequency grid; None if |L| never crosses 1).
    """
    common = dict(
        human_stiffness=human_stiffness, human_damping=human_damping, delay_samples=delay_samples
    )

    def radius(scale):
        return float(_jit_radius(scale * kp, scale * kd, inertia, damping, sample_period, **common))

    rho = radius(1.0)
    gm = _gain_margin(radius)
    return {
        "spectral_radius": rho,
        "gain_margin": gm,
        "gain_margin_db": float(20 * np.log10(gm)) if 0 < gm < np.inf else None,
        "phase_margin_deg": _phase_margin(
            kp, kd, inertia, damping, sample_period, human_stiffness, human_damping, delay_samples
        ),
    }


def _gain_margin(radius) -> float:
    if radius(1.0) >= 1.0:
        lo, hi = 0.0, 1.0
    else:
        lo, hi = 1.0, 2.0
        while radius(hi) < 1.0:
            lo, hi = hi, 2 * hi
            if hi > 1e6:
                return float("inf")
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) < 1.0 else (lo, mid)
    return lo


def _phase_margin(kp, kd, inertia, damping, T, human_stiffness, human_damping, d):
    (n1, n0), (a1, a0) = (
        np.asarray(x) for x in discrete_plant(inertia, damping, T, human_stiffness, human_damping)
    )
    theta = np.logspace(-6, np.log10(np.pi), 20001)
    z = np.exp(1j * theta)
    loop = (kp + kd * (1 - 1 / z) / T) * z ** (-d) * (n1 * z + n0) / (z**2 + a1 * z + a0)
    gain = np.abs(loop)
    crossings = np.nonzero(np.diff(np.sign(gain - 1.0)))[0]
    if crossings.size == 0:
        return None
    # Interpolate each crossover in log-gain between the two grid points that bracket it.
    i = crossings
    t = -np.log(gain[i]) / (np.log(gain[i + 1]) - np.log(gain[i]))
    phase = np.unwrap(np.angle(loop))
    at = phase[i] + t * (phase[i + 1] - phase[i])
    return float(np.min(np.abs(np.degrees(np.angle(np.exp(1j * (at + np.pi)))))))
