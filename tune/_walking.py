"""The walking task's problem: the finite-state walking controller's per-state impedance
gains, tuned (`tune.tune(leg_joints, tune.WalkingTask(...))`, the solve in
`tune._walking_solve`) to track the reference gait inside each state's passive (and so
coupled-stable) set.

Parameters: K_p and K_d of knee and ankle in early stance, mid-stance, push-off and swing
(touchdown blends back to early stance's), and the early and mid-stance equilibrium angles
theta_d: 20 numbers, from `diffsim.leg.walking_gains` at the walking speed (Table IV/V, adapted
to this leg above 1.3 m/s: the timings, gains and equilibria `diffsim simulate --trial
walking` walks; the timings stay as they are). Objective: the RMS knee
and ankle angle error [rad] (both joints pooled, as `diffsim.leg.walking_loss`) against the
reference stride, over `strides` strides after `settle` strides.

Constraints, per state and joint, on the drive's identified damping b and tick T:
- passivity (Colgate and Schenkel): K_p (T/2 + T_d) + K_d <= b - delta, K_p, K_d >= 0. Each
  (K_p, K_d) pair is projected onto its half-space cut by a box (`project_halfspace_box`,
  closed form), so every iterate is passive, and so are the spline blends between states
  (the set is convex and a blend is a convex combination of two of its points);
- coupled stability against a human spring K_h (Elery Appendix B): the exact root test per
  state, joint and K_h, and along every blend between consecutive states; a penalty on
  log |z|max > 0 while solving (inside the passive set it never acts: a passive controller
  coupled to a passive human is stable), checked afterwards.

The Table IV gains (K_d 11-23 N m s/rad against b = 0.42) are far outside the passive set
(Elery rely on coupled stability alone); the start keeps each table K_p up to the passive
limit and cuts K_d to what passivity leaves (`passive_start`), and the result gives the
table gains, the passive start and the tuned gains, each with its errors and margins.

Gradients: contact chatter and state switches make the loss kinked on a scale far below any
useful step, and over a whole stride the exact derivative is dominated by them. Measured at
the 1.1 m/s table gains over one stride: d loss / d K_p (early-stance knee) by reverse mode
-4.5e3 rad/(N m/rad), by central differences 0.67 (h = 1e-3), -0.11 (1e-2), 7e-3 (0.1),
1.2e-3 (1), 1.0e-4 (10). So the gradient used is a central difference over a step that
spans many kinks (`step`, a fraction of each parameter's box: the slope of the loss
smoothed over that width), computed as one vmapped batch of 2 x 20 walks and given to JAX
as the objective's `custom_vjp` (the steps: `tune._walking_solve`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from diffsim import leg

from ._loop import SampledLoop
from ._options import HUMAN_STIFFNESS
from ._projection import project_halfspace_box

STATES = leg.STATES[:4]  # rows of WalkingGains.stiffness / damping
JOINTS = ("knee", "ankle")
EQUILIBRIUM_RANGE = 0.2  # rad: theta_d may move this far from the table's
BLEND_POINTS = 11  # points checked along each spline blend between two states


@dataclasses.dataclass(frozen=True)
class _Space:
    """The scaled coordinates x [20]: K_p / kp_max [8], K_d / kd_max [8], (theta_d - table)
    / EQUILIBRIUM_RANGE [4]; passivity per (state, joint) pair: a . (x_kp, x_kd) <= c."""

    kp_max: np.ndarray  # [4, 2] N m/rad
    kd_max: np.ndarray  # [4, 2] N m s/rad
    a: np.ndarray  # [8, 2]
    c: np.ndarray  # [8]
    lower: np.ndarray  # [20]
    upper: np.ndarray  # [20]
    table: leg.WalkingGains

    def gains(self, x: Float[Array, " 20"]) -> leg.WalkingGains:
        kp = x[:8].reshape(4, 2) * self.kp_max
        kd = x[8:16].reshape(4, 2) * self.kd_max
        theta = self.table.equilibrium + EQUILIBRIUM_RANGE * x[16:].reshape(2, 2)
        return dataclasses.replace(self.table, stiffness=kp, damping=kd, equilibrium=theta)

    def coordinates(self, gains: leg.WalkingGains) -> np.ndarray:
        kp = np.asarray(gains.stiffness) / self.kp_max
        kd = np.asarray(gains.damping) / self.kd_max
        theta = (np.asarray(gains.equilibrium) - np.asarray(self.table.equilibrium)) / (
            EQUILIBRIUM_RANGE
        )
        return np.concatenate([kp.ravel(), kd.ravel(), theta.ravel()])

    def passive_start(self, gains: leg.WalkingGains) -> np.ndarray:
        """A passive point near `gains`: each K_p kept up to its box, K_d cut to what
        passivity leaves (the Euclidean projection would trade stiffness for damping)."""
        x = np.clip(self.coordinates(gains), self.lower, self.upper)
        lag = self.a[:, 0] / self.kp_max.ravel()
        kp = x[:8] * self.kp_max.ravel()
        room = np.maximum(self.c - lag * kp, 0.0)
        x[8:16] = np.minimum(x[8:16], room / self.kd_max.ravel())
        return x

    def project(self, x: Float[Array, " 20"]) -> Float[Array, " 20"]:
        """Onto every pair's passive half-space within the box (and theta_d's box)."""
        pairs = jnp.stack([x[:8], x[8:16]], axis=-1)
        lower = jnp.asarray(self.lower[:16].reshape(2, 8).T)
        upper = jnp.asarray(self.upper[:16].reshape(2, 8).T)
        projected = jax.vmap(project_halfspace_box)(
            pairs, jnp.asarray(self.a), jnp.asarray(self.c), lower, upper
        )
        theta = jnp.clip(x[16:], self.lower[16:], self.upper[16:])
        return jnp.concatenate([projected[:, 0], projected[:, 1], theta])


def _space(joints: leg.LegJoints, table, sample_period: float, margin: float) -> _Space:
    """Boxes K_p in [0, passive limit at K_d = 0], K_d in [0, b - delta] per joint."""
    loops = [SampledLoop.from_joint(getattr(joints, name), sample_period) for name in JOINTS]
    b = np.array([float(loop.damping) for loop in loops])
    lag = np.array([loop.lag for loop in loops])
    room = b - margin
    if not np.all(room > 0):
        from diffsim import InputError

        bad = JOINTS[int(np.argmin(room))]
        raise InputError(
            f"parameter 'damping' of the {bad}: b = {b.min():.6g} N m s/rad leaves no passive "
            f"gains with margin {margin}"
        )
    kp_max = np.broadcast_to(room / lag, (4, 2)).copy()
    kd_max = np.broadcast_to(room, (4, 2)).copy()
    # A hair inside, so rounding never leaves a projected point on the wrong side.
    c = np.broadcast_to(room * (1 - 1e-9), (4, 2)).ravel()
    a = np.stack([(lag * kp_max).ravel(), kd_max.ravel()], axis=-1)
    lower = np.concatenate([np.zeros(16), -np.ones(4)])
    upper = np.ones(20)
    return _Space(kp_max, kd_max, a, c, lower, upper, table)


def walking_start(speed: float, subject: str = "able-bodied") -> leg.WalkingGains:
    """The gains tuning starts from (before the passive projection) and keeps the timing of:
    what `diffsim simulate --trial walking` walks at `speed`, `diffsim.leg.walking_gains`.
    At 1.6 m/s Table V's own timing lands the heel late (`diffsim.leg._leg_gains`), and no
    parameter the tuner moves changes timing."""
    return leg.walking_gains(speed, subject)


def leg_joints(model, path=None) -> leg.LegJoints:
    """The leg's joints with a model file's joint at the knee (`diffsim.leg.knee_joints`: the
    one mapping, as `diffsim simulate --trial walking` walks it)."""
    return leg.knee_joints(model.joint, model.document.get("parameters", {}), path=path)


def walking_errors(
    gains: leg.WalkingGains,
    joints: leg.LegJoints,
    reference: leg.ReferenceGait,
    trial: leg.WalkingTrial,
    settle: int = 0,
) -> Float[Array, " 2"]:
    """RMS knee and ankle angle errors [rad] against the reference, from tick `settle` on.

    Walked on the contact `diffsim simulate --trial walking` solves (converged: the gradient
    is a central difference, so no reverse pass needs the one-iteration solver)."""
    model = leg.leg_mjx_model(trial.sample_period, iterations=leg.CONVERGED_ITERATIONS)
    out = leg.simulate_leg(joints, leg.walking_controller(gains, reference), trial, model=model)
    error = (out.qpos[:, 3:5] - out.reference)[settle:]  # qpos columns knee, ankle
    return jnp.sqrt(jnp.mean(error * error, axis=0))


def central_difference_gradient(
    batch: Callable, x: np.ndarray, step: float, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """The central-difference slope of a function over +-`step` in each coordinate (clipped
    into [lower, upper]); `batch` evaluates it at the 2 n points [2 n, n] at once."""
    eye = np.eye(x.shape[0]) * step
    plus, minus = np.minimum(x + eye, upper), np.maximum(x - eye, lower)
    values = np.asarray(batch(jnp.asarray(np.concatenate([plus, minus]))))
    n = x.shape[0]
    width = np.diagonal(plus - minus)
    return np.where(width > 0, (values[:n] - values[n:]) / np.where(width > 0, width, 1.0), 0.0)


def _with_gradient(value: Callable, gradient: Callable) -> Callable:
    """x -> (value(x), value(x)) whose reverse-mode derivative is `gradient(x)` (both run
    eagerly on concrete arrays, each a compiled function); the second output is jaxopt's aux."""

    @jax.custom_vjp
    def f(x):
        v = value(x)
        return v, v

    def forward(x):
        return f(x), x

    def backward(x, cotangents):
        return (cotangents[0] * jnp.asarray(gradient(np.asarray(x))),)

    f.defvjp(forward, backward)
    return f


def _radii(kp, kd, joints, sample_period, human_stiffness, human_damping):
    """|z|max [..., joint, K_h] for gains kp, kd [..., 2] (columns knee, ankle)."""
    kh = jnp.asarray(human_stiffness)
    out = []
    for j, name in enumerate(JOINTS):
        loop = SampledLoop.from_joint(
            getattr(joints, name), sample_period, human_damping=human_damping
        )
        out.append(loop.spectral_radius(kp[..., j, None], kd[..., j, None], kh))
    return jnp.stack(out, axis=-2)


def performance(errors: Float[Array, " 2"]) -> dict[str, float]:
    """RMS knee and ankle errors [rad] and [deg], and the pooled objective [rad]."""
    knee, ankle = (float(e) for e in np.asarray(errors))
    pooled = math.sqrt((knee * knee + ankle * ankle) / 2)
    return {
        "objective": pooled,
        "rms_knee": knee,
        "rms_ankle": ankle,
        "rms_knee_deg": math.degrees(knee),
        "rms_ankle_deg": math.degrees(ankle),
    }


def walking_constraints(
    gains: leg.WalkingGains,
    joints: leg.LegJoints,
    sample_period: float,
    margin: float,
    human_stiffness: Sequence[float] = HUMAN_STIFFNESS,
    human_damping: float = 0.0,
) -> dict[str, Any]:
    """Every constraint's margin: per state and joint, passivity (b - K_p (T/2 + T_d) - |K_d|
    - delta [N m s/rad]), gain bounds (K_p, K_d >= 0) and coupled stability per K_h (1 -
    |z|max, with gain and phase margins); per joint, stability along the blends between
    consecutive states (the worst of `BLEND_POINTS` points on each)."""
    kp, kd = np.asarray(gains.stiffness), np.asarray(gains.damping)
    out: dict[str, Any] = {}
    loops = {
        name: SampledLoop.from_joint(
            getattr(joints, name), sample_period, human_damping=human_damping
        )
        for name in JOINTS
    }
    for s, state in enumerate(STATES):
        for j, name in enumerate(JOINTS):
            loop = loops[name]
            p, d = float(kp[s, j]), float(kd[s, j])
            passive = float(loop.passivity_margin(p, d)) - margin
            out[f"passivity.{state}.{name}"] = {
                "margin": passive,
                "unit": "N m s/rad",
                "ok": passive >= 0,
                "required_margin": margin,
            }
            out[f"bound.{state}.{name}"] = {"margin": min(p, d), "ok": min(p, d) >= 0}
            for k in human_stiffness:
                m = loop.margins(p, d, k)
                out[f"stability.{state}.{name}.kh_{k:g}"] = {
                    "human_stiffness": k,
                    "margin": 1.0 - m["spectral_radius"],
                    "unit": "1 - |z|max",
                    "ok": m["spectral_radius"] < 1.0,
                    **m,
                }
    # Blends: early -> mid -> push-off -> swing -> (touchdown) -> early stance.
    order = [0, 1, 2, 3, 0]
    s = np.linspace(0.0, 1.0, BLEND_POINTS)[:, None]
    path_kp = np.concatenate(
        [(1 - s) * kp[a] + s * kp[b] for a, b in zip(order[:-1], order[1:], strict=True)]
    )
    path_kd = np.concatenate(
        [(1 - s) * kd[a] + s * kd[b] for a, b in zip(order[:-1], order[1:], strict=True)]
    )
    radii = np.asarray(
        jax.jit(_radii, static_argnums=(3, 4, 5))(
            jnp.asarray(path_kp),
            jnp.asarray(path_kd),
            joints,
            sample_period,
            tuple(human_stiffness),
            human_damping,
        )
    )  # [points, joint, K_h]
    for j, name in enumerate(JOINTS):
        worst = float(np.max(radii[:, j]))
        out[f"stability.blends.{name}"] = {
            "margin": 1.0 - worst,
            "unit": "1 - |z|max",
            "ok": worst < 1.0,
            "points": int(radii.shape[0]),
        }
    return out


def named_gains(gains: leg.WalkingGains) -> dict[str, float]:
    """Flat names "STATE.JOINT.kp|kd|theta_d" -> value [SI] (GAINS.json's, in its order)."""
    kp, kd = np.asarray(gains.stiffness), np.asarray(gains.damping)
    theta = np.asarray(gains.equilibrium)
    out = {}
    for s, state in enumerate(STATES):
        for j, name in enumerate(JOINTS):
            out[f"{state}.{name}.kp"] = float(kp[s, j])
            out[f"{state}.{name}.kd"] = float(kd[s, j])
            if s < 2:
                out[f"{state}.{name}.theta_d"] = float(theta[s, j])
    return out
