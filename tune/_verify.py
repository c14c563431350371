"""verify: gains checked afresh, independently of the optimiser: a new simulation of the task
and the exact margins (root tests, gain margin by bisection, phase margin from the loop's
crossovers), against every constraint; over the samples, the share each holds for.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

import diffsim
from diffsim._batch import batch_mesh, gather, shard_batch, shard_padded

from . import _objectives as O
from ._loop import SampledLoop, StabilityRequirement


def batch_terms(structure: str, gains, joints: diffsim.Joint, task: O.Task) -> dict:
    """`evaluate` for every joint of a batch (leading axis) under one set of gains."""
    controller = O.build_controller(structure, gains)
    return jax.vmap(lambda j: O.evaluate(j, controller, task))(joints)


_batch_terms = jax.jit(batch_terms, static_argnames="structure")


def spread(joints, robust: bool, mesh: Mesh, weights=None):
    """(joints, weights): the samples padded and sharded over the mesh when robust and there
    are several devices; `weights` per sample (default 1), 0 per padding row."""
    sharded = robust and mesh.devices.size > 1
    n = int(np.shape(jax.tree.leaves(joints)[0])[0])
    if sharded:
        joints, n = shard_padded(joints, mesh)
    rows = int(np.shape(jax.tree.leaves(joints)[0])[0])
    per_sample = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    weights = jnp.asarray(np.concatenate([per_sample, np.zeros(rows - n)]))
    return joints, shard_batch(weights, mesh) if sharded else weights


def stability_entries(
    loop: SampledLoop, kp: float, kd: float, requirement: StabilityRequirement, prefix: str = ""
) -> dict[str, Any]:
    """Per K_h: the radius, gain-margin and phase-margin constraints with their margins."""
    out: dict[str, Any] = {}
    for kh in requirement.human_stiffness:
        m = loop.margins(kp, kd, kh)
        ok = requirement.judge(m)
        gm, pm = m["gain_margin_db"], m["phase_margin_deg"]
        out[f"{prefix}stability_kh_{kh:g}"] = {
            "human_stiffness": kh,
            "margin": 1.0 - requirement.radius_margin - m["spectral_radius"],
            "unit": "1 - |z|max",
            "ok": ok["radius"],
            **m,
        }
        out[f"{prefix}gain_margin_kh_{kh:g}"] = {
            "human_stiffness": kh,
            "margin": math.inf
            if gm is None and m["gain_margin"] > 1
            else (gm or -math.inf) - requirement.min_gain_margin_db,
            "unit": "dB",
            "required": requirement.min_gain_margin_db,
            "ok": ok["gain_margin"],
        }
        out[f"{prefix}phase_margin_kh_{kh:g}"] = {
            "human_stiffness": kh,
            "margin": math.inf if pm is None else pm - requirement.min_phase_margin_deg,
            "unit": "deg",
            "required": requirement.min_phase_margin_deg,
            "ok": ok["phase_margin"],
        }
    return out


def verify(
    joint: diffsim.Joint,
    joints: diffsim.Joint | None,
    task: O.Task,
    structure: str,
    gains: Mapping[str, float],
    *,
    margin: float,
    stability: StabilityRequirement,
    bounds: Mapping[str, tuple[float, float]],
    fraction: float = 0.99,
    mesh: Mesh | None = None,
) -> dict[str, Any]:
    """Check gains in a fresh simulation and with the exact margins (samples over `mesh`).

    Returns {"performance": the nominal joint's metrics (and `mean_objective` over samples),
    "constraints": name -> {margin, unit, ok, ...}, "robust": per-constraint shares and
    violating sample indices (None without samples)}.
    """
    period = task.inputs.sample_period
    arrays = {k: jnp.asarray(float(v)) for k, v in gains.items()}
    one = jax.tree.map(lambda leaf: jnp.asarray(leaf)[None], joint)
    nominal = {k: float(v[0]) for k, v in _batch_terms(structure, arrays, one, task).items()}
    kp, kd = gains["kp"], gains["kd"]
    loop = SampledLoop.from_joint(joint, period)
    passive = float(loop.passivity_margin(kp, kd)) - margin
    constraints: dict[str, Any] = {
        "passivity": {
            "margin": passive,
            "unit": O.gain_unit("kd", joint.kind),
            "ok": passive >= 0,
            "required_margin": margin,
        },
        **stability_entries(loop, kp, kd, stability),
    }
    for name, peak, limit in (
        ("torque_limit", nominal["peak_torque"], task.torque_limit),
        ("velocity_limit", nominal["peak_velocity"], task.velocity_limit),
    ):
        if math.isfinite(limit):
            constraints[name] = {
                "margin": limit - peak,
                "peak": peak,
                "limit": limit,
                "ok": peak <= limit,
            }
    for name, value in gains.items():
        lo, hi = bounds[name]
        room = min(value - lo, hi - value)
        constraints[f"bound_{name}"] = {
            "margin": room,
            "bounds": [lo, hi],
            "ok": room >= -1e-12 * max(abs(hi), 1.0),
            "active": room <= 1e-6 * max(abs(hi), 1.0),
        }
    robust = None
    if joints is not None:
        robust = _robust_check(joints, structure, task, arrays, margin, stability, fraction, mesh)
        nominal["mean_objective"] = robust.pop("mean_objective")
        nominal["mean_cost"] = robust.pop("mean_cost")
    return {"performance": nominal, "constraints": constraints, "robust": robust}


@functools.partial(jax.jit, static_argnames=("period", "requirement"))
def _radii(kp, kd, joints, period, requirement: StabilityRequirement):
    """[samples, K_h, 3] of `SampledLoop.requirement_radii`, one compiled program."""

    def per_joint(j):
        loop = SampledLoop.from_joint(j, period)
        return jnp.stack(
            [loop.requirement_radii(kp, kd, kh, requirement) for kh in requirement.human_stiffness]
        )

    return jax.vmap(per_joint)(joints)


def _robust_check(joints, structure, task, gains, margin, stability, fraction, mesh):
    period = task.inputs.sample_period
    rows, _ = spread(joints, True, batch_mesh() if mesh is None else mesh)
    n = int(np.shape(joints.total_damping)[0])
    terms = {k: gather(v)[:n] for k, v in _batch_terms(structure, gains, rows, task).items()}
    loops = jax.vmap(lambda j: SampledLoop.from_joint(j, period))(joints)
    ok = {"passivity": np.asarray(loops.passivity_margin(gains["kp"], gains["kd"])) >= margin}
    radii = gather(_radii(gains["kp"], gains["kd"], rows, period, stability))[:n]
    for column, kh in enumerate(stability.human_stiffness):
        ok[f"stability_kh_{kh:g}"] = radii[:, column, 0] < 1 - stability.radius_margin
        ok[f"gain_margin_kh_{kh:g}"] = radii[:, column, 1] < 1
        ok[f"phase_margin_kh_{kh:g}"] = radii[:, column, 2] < 1
    if math.isfinite(task.torque_limit):
        ok["torque_limit"] = np.asarray(terms["peak_torque"]) <= task.torque_limit
    if math.isfinite(task.velocity_limit):
        ok["velocity_limit"] = np.asarray(terms["peak_velocity"]) <= task.velocity_limit
    every = np.all(np.stack(list(ok.values())), axis=0)
    return {
        "samples": n,
        "fraction": fraction,
        "fraction_all": float(np.mean(every)),
        "fractions": {k: float(np.mean(v)) for k, v in ok.items()},
        "violations": {k: np.nonzero(~v)[0].tolist()[:1000] for k, v in ok.items()},
        "mean_objective": float(np.mean(terms["objective"])),
        "mean_cost": float(np.mean(terms["cost"])),
    }


@functools.partial(jax.jit, static_argnames="structure")
def _jit_trajectory(structure, gains, joint, task):
    return O.trajectory(joint, O.build_controller(structure, gains), task)


def traces(joint, task, structure, baseline, tuned, points: int = 400) -> dict[str, list[float]]:
    """Before/after trajectories, thinned to about `points` samples, for the report."""
    out: dict[str, list[float]] = {}
    n = task.inputs.reference.shape[0]
    every = max(1, n // points)
    out["time"] = np.asarray(task.inputs.time)[::every].tolist()
    key = "reference" if task.kind == "track" else "external"
    out[key] = np.asarray(getattr(task.inputs, key))[::every].tolist()
    for label, gains in (("baseline", baseline), ("tuned", tuned)):
        trajectory = _jit_trajectory(
            structure, {k: jnp.asarray(float(v)) for k, v in gains.items()}, joint, task
        )
        out[f"position_{label}"] = np.asarray(trajectory.position)[::every].tolist()
        out[f"command_{label}"] = np.asarray(trajectory.command)[::every].tolist()
    return out
