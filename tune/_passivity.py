"""Passivity of a sampled impedance law (Colgate and Schenkel; Abbott and Okamura).

A PD / impedance law tau = -K q - B dq, sampled every T with a zero-order hold and the
backward-difference velocity, on a device of viscous damping b is passive if and only if

    b > K T / 2 + |B|.

For any linear discrete law H(z) (position in, torque out) the condition is

    b > (T / 2) Re{(1 - e^{-jwT}) H(e^{jwT})} / (1 - cos wT)   for 0 <= w <= pi / T,

which `required_damping` evaluates on a frequency grid; with an input delay of d samples
H(z) becomes z^-d H(z). Written as 1 - e^{-j theta} = 2 j sin(theta/2) e^{-j theta/2} the ratio is
(T / 2) Re{j e^{-j theta/2} H} / sin(theta/2), which has no 0/0 at low frequency.

The device mass does not enter, and the human's damping cannot be counted on, so neither
appears here. With encoder quantisation Delta the stiffness must also satisfy
K <= 2 f_c / Delta, f_c the Coulomb friction (Abbott and Okamura 2005).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

# Grid of theta = w T in (0, pi]; the lower end stands in for w -> 0.
_GRID = 20001
_THETA_MIN = 1e-6


def passivity_limit(
    damping: ArrayLike,
    sample_period: float,
    kd: ArrayLike = 0.0,
    *,
    delay: float = 0.0,
    quantisation: float | None = None,
    coulomb: ArrayLike = 0.0,
) -> Float[Array, ...]:
    """The largest passive stiffness K_p [N m/rad] for a given K_d [N m s/rad].

    Without delay this is Colgate and Schenkel's 2 (b - |B|) / T exactly. With an input
    delay T_d [s] it is 2 (b - |B|) / (T + 2 T_d), which is exact for B = 0 and conservative
    otherwise (checked against `required_damping`). With an encoder step `quantisation`
    Delta [rad] it is also at most 2 f_c / Delta, f_c = `coulomb` [N m]. Negative when no
    stiffness is passive (|B| >= b).
    """
    damping = jnp.asarray(damping)
    limit = 2 * (damping - jnp.abs(kd)) / (sample_period + 2 * delay)
    if quantisation is not None and quantisation > 0:
        limit = jnp.minimum(limit, 2 * jnp.asarray(coulomb) / quantisation)
    return limit


def passivity_margin(
    kp: ArrayLike,
    kd: ArrayLike,
    damping: ArrayLike,
    sample_period: float,
    *,
    delay: float = 0.0,
) -> Float[Array, ...]:
    """b - K_p (T/2 + T_d) - |K_d| [N m s/rad]: positive when passive (the tuner's constraint)."""
    return jnp.asarray(damping) - kp * (sample_period / 2 + delay) - jnp.abs(kd)


def frequency_grid(sample_period: float, n: int = _GRID) -> Float[Array, " n"]:
    """theta = w T from near 0 to pi (the Nyquist frequency)."""
    return jnp.linspace(_THETA_MIN, math.pi, n)


def pd_law(kp: ArrayLike, kd: ArrayLike, sample_period: float, delay_samples: int = 0):
    """H(z) = z^-d (K_p + K_d (1 - z^-1) / T) as a function of z (array in, array out)."""

    def H(z):
        # Strict promotion: lift the real gains to the complex grid's dtype explicitly.
        p, d = (jnp.asarray(g).astype(z.dtype) for g in (kp, kd))
        return (p + d * (1 - 1 / z) / sample_period) * z ** (-delay_samples)

    return H


def required_damping(H, sample_period: float, *, n: int = _GRID) -> Float[Array, ""]:
    """The least device damping b [N m s/rad] that makes the discrete law H(z) passive.

    `H` maps complex z on the unit circle to the law's (position -> torque) response.
    """
    theta = frequency_grid(sample_period, n)
    z = jax.lax.complex(jnp.cos(theta), jnp.sin(theta))
    half = jax.lax.complex(jnp.cos(theta / 2), -jnp.sin(theta / 2))
    ratio = (sample_period / 2) * jnp.real(1j * half * H(z)) / jnp.sin(theta / 2)
    return jnp.max(ratio)


def is_passive(
    kp: float,
    kd: float,
    damping: float,
    sample_period: float,
    *,
    delay_samples: int = 0,
    quantisation: float | None = None,
    coulomb: float = 0.0,
) -> bool:
    """The exact frequency test for a PD law with d samples of input delay, plus the
    quantisation bound K_p <= 2 f_c / Delta when an encoder step is given."""
    need = float(required_damping(pd_law(kp, kd, sample_period, delay_samples), sample_period))
    ok = damping > need
    if quantisation is not None and quantisation > 0:
        ok = ok and kp <= 2 * coulomb / quantisation
    return bool(ok)
