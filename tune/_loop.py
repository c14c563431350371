"""SampledLoop: the sampled PD loop on a joint, the one home of its passivity and stability maths.

Built from a `diffsim.Joint` (its total inertia I and total viscous damping b, motor terms
reflected through the gear; its drive delay plus any extra input delay, in samples) and the
controller tick T, it answers, for gains (K_p, K_d):

- passivity (Colgate and Schenkel): margin b - K_p (T/2 + T_d) - |K_d| [N m s/rad], the
  half-space a . (K_p, K_d) <= b - delta the tuner projects onto, and the limit K_p,max(K_d);
- coupled stability against a human spring K_h (Elery Appendix B): the spectral radius of the
  closed loop, the stability limit K_p,max(K_d), the gain and phase margins; and the two
  root tests the tuner requires margins by: the loop with both gains scaled by the gain
  margin, and the loop rotated by the phase margin, must stay stable.

`passivity`, `tune` (every task), the region plot and the report all build one of these, so a
geared model has one passive region wherever it is drawn. Its leaves may carry a batch axis
(a posterior's joints): every method broadcasts or `vmap`s.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

import diffsim

from ._passivity import passivity_limit, passivity_margin
from ._stability import (
    discrete_plant,
    loop_polynomial,
    margins,
    polynomial_radius,
    spectral_radius,
    stability_limit,
)


class SampledLoop(eqx.Module):
    """A PD law sampled every `sample_period` on a joint of `inertia` and `damping`.

    Attributes:
        inertia: total inertia I [kg m^2 or kg] (link + n^2 motor).
        damping: total viscous damping b [N m s/rad or N s/m] (link + n^2 motor).
        sample_period: controller tick T [s] (static).
        delay_samples: input delay d in whole ticks (drive delay + extra) (static).
        human_damping: B_h [N m s/rad] of the human model (0: a pure spring, the worst case).
    """

    inertia: Float[Array, "*batch"]
    damping: Float[Array, "*batch"]
    sample_period: float = eqx.field(static=True)
    delay_samples: int = eqx.field(static=True, default=0)
    human_damping: float = eqx.field(static=True, default=0.0)

    @classmethod
    def from_joint(
        cls,
        joint: diffsim.Joint,
        sample_period: float,
        *,
        delay: float = 0.0,
        human_damping: float = 0.0,
    ) -> SampledLoop:
        """The loop of `joint` at tick `sample_period` [s] with `delay` [s] of extra input
        delay (a whole number of ticks; `InputError` naming 'delay' otherwise)."""
        extra = delay / sample_period
        if delay < 0 or abs(extra - round(extra)) > 1e-6:
            raise diffsim.InputError(
                f"delay {delay} s is not a whole number of sample periods ({sample_period} s)",
                parameter="delay",
            )
        return cls(
            jnp.asarray(joint.total_inertia),
            jnp.asarray(joint.total_damping),
            float(sample_period),
            int(joint.drive.delay) + int(round(extra)),
            float(human_damping),
        )

    @property
    def delay(self) -> float:
        """T_d [s]."""
        return self.delay_samples * self.sample_period

    @property
    def lag(self) -> float:
        """T/2 + T_d [s]: what K_p costs in damping."""
        return self.sample_period / 2 + self.delay

    # Passivity ----------------------------------------------------------------------------

    def passivity_margin(self, kp: ArrayLike, kd: ArrayLike) -> Float[Array, "*batch"]:
        """b - K_p (T/2 + T_d) - |K_d| [N m s/rad]: >= 0 when passive."""
        return passivity_margin(kp, kd, self.damping, self.sample_period, delay=self.delay)

    def passivity_limit(
        self,
        kd: ArrayLike = 0.0,
        *,
        margin: float = 0.0,
        quantisation: float | None = None,
        coulomb: ArrayLike = 0.0,
    ) -> Float[Array, "*batch"]:
        """The largest passive K_p [N m/rad] at K_d with margin delta [N m s/rad] (and the
        encoder bound 2 f_c / Delta when `quantisation` is given)."""
        return passivity_limit(
            self.damping - margin,
            self.sample_period,
            kd,
            delay=self.delay,
            quantisation=quantisation,
            coulomb=coulomb,
        )

    def halfspace(self, margin: float = 0.0) -> tuple[np.ndarray, Float[Array, "*batch"]]:
        """(a [2], c): passive with margin delta iff a . (K_p, |K_d|) <= c = b - delta."""
        return np.array([self.lag, 1.0]), self.damping - margin

    # Coupled stability --------------------------------------------------------------------

    def spectral_radius(
        self, kp: ArrayLike, kd: ArrayLike, human_stiffness: ArrayLike, *, rotation: float = 0.0
    ) -> Float[Array, "*batch"]:
        """|z|max of the loop coupled to a human spring K_h [N m/rad] (< 1 stable), the
        controller turned by e^{-j rotation} when `rotation` [rad] is given."""

        def one(inertia, damping, kp, kd, kh):
            return spectral_radius(
                kp,
                kd,
                inertia,
                damping,
                self.sample_period,
                human_stiffness=kh,
                human_damping=self.human_damping,
                delay_samples=self.delay_samples,
                rotation=rotation,
            )

        return jnp.vectorize(one)(self.inertia, self.damping, kp, kd, human_stiffness)

    def requirement_radii(
        self,
        kp: ArrayLike,
        kd: ArrayLike,
        human_stiffness: ArrayLike,
        requirements: StabilityRequirement,
    ) -> Float[Array, "*batch 3"]:
        """[..., 3]: |z|max of the loop, of the loop with both gains times the required gain
        margin, and the worst of the loop turned by fractions of the required phase margin:
        all < 1 iff the requirement holds (up to the rotations sampled)."""
        gain = 10 ** (requirements.min_gain_margin_db / 20)
        phase = math.radians(requirements.min_phase_margin_deg)
        rotations = [f * phase for f in requirements.rotations if phase > 0]

        def one(inertia, damping, kp, kd, kh):
            # One plant (one matrix exponential) for the nominal, scaled and turned loops.
            plant = discrete_plant(inertia, damping, self.sample_period, kh, self.human_damping)

            def radius(p, d, rotation=0.0):
                return polynomial_radius(
                    loop_polynomial(plant, p, d, self.sample_period, self.delay_samples, rotation)
                )

            nominal = radius(kp, kd)
            scaled = radius(gain * kp, gain * kd)
            turned = [radius(kp, kd, r) for r in rotations]
            worst_turn = jnp.max(jnp.stack(turned)) if turned else nominal
            return jnp.stack([nominal, scaled, worst_turn])

        return jnp.vectorize(one, signature="(),(),(),(),()->(k)")(
            self.inertia, self.damping, kp, kd, human_stiffness
        )

    def stability_limit(self, kd: ArrayLike, human_stiffness: float) -> Float[Array, "*batch"]:
        """The largest K_p [N m/rad] with the loop stable for all of (0, K_p] at K_d."""
        limit = jax.vmap(
            lambda d: stability_limit(
                d,
                self.inertia,
                self.damping,
                self.sample_period,
                human_stiffness=human_stiffness,
                human_damping=self.human_damping,
                delay_samples=self.delay_samples,
            )
        )
        kd = jnp.asarray(kd, dtype=float)
        return limit(kd.ravel()).reshape(kd.shape)

    def margins(self, kp: float, kd: float, human_stiffness: float) -> dict[str, float]:
        """Spectral radius, gain margin (factor and dB) and phase margin [deg] at one point
        (an unbatched loop), as `tune._stability.margins`."""
        return margins(
            kp,
            kd,
            float(self.inertia),
            float(self.damping),
            self.sample_period,
            human_stiffness=human_stiffness,
            human_damping=self.human_damping,
            delay_samples=self.delay_samples,
        )


class StabilityRequirement(eqx.Module):
    """What coupled stability must leave to spare, per human stiffness.

    Attributes:
        human_stiffness: K_h [N m/rad] values the loop is coupled to.
        min_gain_margin_db: required gain margin [dB] (both gains scaled together).
        min_phase_margin_deg: required phase margin [deg].
        radius_margin: required 1 - |z|max of the nominal loop.
        rotations: fractions of the phase margin at which the turned loop is root-tested
            (the margin itself by default: the turned loop's poles cross the unit circle
            once, at the phase margin, for the loops the tests sweep).
    """

    human_stiffness: tuple[float, ...] = eqx.field(static=True, default=(100.0, 1000.0, 10000.0))
    min_gain_margin_db: float = eqx.field(static=True, default=6.0)
    min_phase_margin_deg: float = eqx.field(static=True, default=30.0)
    radius_margin: float = eqx.field(static=True, default=0.0)
    rotations: tuple[float, ...] = eqx.field(static=True, default=(1.0,))

    def __check_init__(self):
        if not (self.min_gain_margin_db >= 0 and math.isfinite(self.min_gain_margin_db)):
            raise ValueError(
                f"min_gain_margin_db must be a finite number >= 0, got {self.min_gain_margin_db}"
            )
        if not (0 <= self.min_phase_margin_deg < 180):
            raise ValueError(
                f"min_phase_margin_deg must be in [0, 180), got {self.min_phase_margin_deg}"
            )
        if not (0 <= self.radius_margin < 1):
            raise ValueError(f"radius_margin must be in [0, 1), got {self.radius_margin}")
        if any(not k >= 0 for k in self.human_stiffness):
            raise ValueError(f"human_stiffness must be >= 0, got {self.human_stiffness}")

    def judge(self, m: dict) -> dict[str, bool]:
        """Per requirement, whether `SampledLoop.margins` output `m` meets it."""
        gm, pm = m["gain_margin_db"], m["phase_margin_deg"]
        stable = m["spectral_radius"] < 1.0 - self.radius_margin
        return {
            "radius": bool(stable),
            # None: no finite factor destabilises (inf), or |L| never reaches 1.
            "gain_margin": bool(stable and (gm is None or gm >= self.min_gain_margin_db)),
            "phase_margin": bool(stable and (pm is None or pm >= self.min_phase_margin_deg)),
        }
