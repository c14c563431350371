"""Domain-randomization ranges from an identified model: the central `mass` of each parameter.

From the posterior samples (`identify --mcmc` writes MODEL.posterior.npz beside MODEL.json,
named in its "mcmc" key; read by `diffsim.documents.posterior`) when there are any; else from the posterior summary in MODEL.json
(its q05 and q95, the central 90 %); else from the least-squares fit, as the normal
approximation value +- z std (the `std` MODEL.json gives, the robust one where it has one).
Each parameter is given in SI units and as the MuJoCo attribute of the standalone MJCF export
it maps to, with its correlations beside it: a uniform box draws each parameter on its own,
so two strongly correlated parameters (damping and Coulomb friction, typically) get corners
the data rule out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from scipy.stats import norm

from .._units import parameter_unit
from ..documents.model import _NONNEGATIVE, _POSITIVE, Model
from ..documents.posterior import load_posterior
from ._mjcf import BODY_SHARE, pendulum
from ._terms import GRAVITY, joint_terms

VERSION = 1


def posterior_samples(
    model_path: str | Path, document: Mapping
) -> tuple[dict[str, np.ndarray] | None, tuple[str, ...]]:
    """name -> samples [n] of the joint parameters in the `.npz` MODEL.json names in "mcmc"
    (noise scales dropped), and a warning when it names one that is not there.

    Raises:
        InputError: the file is there but unreadable or not physical (`load_posterior`).
    """
    name = (document.get("mcmc") or {}).get("samples_file")
    if not name:
        return None, ()
    path = Path(model_path).with_name(Path(name).name)
    if not path.exists():
        return None, (f"{path}: the posterior samples MODEL.json names are missing; ranges "
                      "from its posterior summary instead",)  # fmt: skip
    samples, names = load_posterior(path)
    return {n: samples[:, j] for j, n in enumerate(names)}, ()


def randomization_ranges(
    model: Model, mass: float, *, samples: Mapping[str, np.ndarray] | None = None
) -> tuple[dict, tuple[str, ...]]:
    """The ranges document and its warnings.

    Args:
        model: the identified model (its document holds values, std, posterior summaries).
        mass: the central probability each range holds, in (0, 1).
        samples: posterior samples, name -> [n] (`posterior_samples`); None for none.
    """
    if not 0 < mass < 1:
        raise ValueError(f"mass must be in (0, 1), got {mass}")
    document = model.document
    parameters = document.get("parameters", {})
    warnings: list[str] = []
    ranges = {}
    for name, entry in parameters.items():
        low, high, source = _interval(name, entry, mass, samples, warnings)
        ranges[name] = {
            "unit": entry.get("unit") or parameter_unit(name, model.joint.kind),
            "value": float(entry["value"]),
            "low": low,
            "high": high,
            "source": source,
            "mujoco": _mujoco(name, low, high, model),
        }
    names, matrix, where = _correlation(document, samples)
    for i, name in enumerate(names):
        if name in ranges:
            ranges[name]["correlation"] = {
                other: round(float(matrix[i, j]), 4) for j, other in enumerate(names) if j != i
            }
    strong = [
        f"{a} and {b} ({matrix[i, j]:+.2f})"
        for i, a in enumerate(names)
        for j, b in enumerate(names)
        if j > i and abs(matrix[i, j]) >= 0.5
    ]
    if strong:
        warnings.append(
            "a uniform box ignores the correlation of " + ", ".join(strong) + ": sample them "
            "jointly (the posterior samples, or the normal with MODEL.json's covariance)"
        )
    out = {
        "version": VERSION,
        "mass": mass,
        "joint": model.joint.kind,
        "friction": model.joint.friction,
        "correlation": {"names": list(names), "matrix": matrix.tolist(), "from": where},
        "parameters": ranges,
        "warnings": warnings,
    }
    return out, tuple(warnings)


def _interval(name, entry, mass, samples, warnings) -> tuple[float, float, str]:
    value = float(entry["value"])
    tail = (1 - mass) / 2
    if samples is not None and name in samples:
        low, high = np.quantile(samples[name], (tail, 1 - tail))
        return float(low), float(high), f"posterior samples ({len(samples[name])})"
    posterior = entry.get("posterior")
    if posterior and math.isclose(mass, 0.9) and {"q05", "q95"} <= set(posterior):
        return float(posterior["q05"]), float(posterior["q95"]), "posterior q05-q95"
    z = float(norm.ppf(1 - tail))
    if posterior and "std" in posterior:
        centre, std, source = float(posterior["mean"]), float(posterior["std"]), "posterior"
        warnings.append(f"{name}: no posterior samples for a {mass:g} range; normal approximation "
                        "of the posterior mean and std")  # fmt: skip
    else:
        centre, std, source = value, float(entry.get("std") or 0.0), "least squares"
    if entry.get("fixed") or std == 0:
        return value, value, "fixed in the fit (not identified)"
    low, high = centre - z * std, centre + z * std
    floor = 0.0 if name in _POSITIVE | _NONNEGATIVE else -math.inf
    if low < floor:
        warnings.append(f"{name}: the normal range reaches {low:.6g}, below its physical bound "
                        f"{floor:g}; clipped (the interval is not symmetric there)")  # fmt: skip
        low = floor
    return low, high, f"{source}, normal approximation +-{z:.3f} std"


def _mujoco(name: str, low: float, high: float, model: Model) -> dict | None:
    """Where the parameter lands in the standalone MJCF (`joint_mjcf`), and its range there."""
    j, d = model.joint, model.joint.drive
    n = float(d.gear_ratio)
    terms = joint_terms(j)
    body = BODY_SHARE * terms.inertia
    length = pendulum(terms)[1] if terms.gravity and terms.kind == "rotary" else math.nan
    reflected = {
        # name: (attribute, MjModel field, value at low, value at high)
        "inertia": ("joint armature", "dof_armature", lambda v: v + n**2 * float(d.motor_inertia) - body),
        "motor_inertia": ("joint armature", "dof_armature", lambda v: float(j.inertia) + n**2 * v - body),
        "damping": ("joint damping", "dof_damping", lambda v: v + n**2 * float(d.motor_damping)),
        "motor_damping": ("joint damping", "dof_damping", lambda v: float(j.damping) + n**2 * v),
        "coulomb": ("joint frictionloss", "dof_frictionloss", lambda v: v + n * float(d.motor_coulomb)),
        "motor_coulomb": ("joint frictionloss", "dof_frictionloss", lambda v: float(j.coulomb) + n * v),
        "gravity": ("link inertial mass", "body_mass", lambda v: abs(v) / (GRAVITY * length)),
        "offset": ("actuator joint_offset biasprm[0]", "actuator_biasprm", lambda v: -v),
        "torque_limit": ("actuator joint_motor forcerange (+-)", "actuator_forcerange", lambda v: v / n),
        "gear_ratio": ("actuator joint_motor gear", "actuator_gear", lambda v: v),
        "lower_limit": ("joint range[0]", "jnt_range", lambda v: v),
        "upper_limit": ("joint range[1]", "jnt_range", lambda v: v),
    }  # fmt: skip
    if name == "gravity_angle":
        return {"attribute": "link inertial pos", "field": "body_ipos",
                "note": "pos = l (sin a, 0, -cos a) at the angle a; l as exported"}  # fmt: skip
    if name not in reflected or (name == "gravity" and math.isnan(length)):
        return None  # Stribeck, LuGre, cogging, delay, stop stiffness: no one MuJoCo number
    attribute, field, to = reflected[name]
    a, b = to(low), to(high)
    return {"attribute": attribute, "field": field, "low": min(a, b), "high": max(a, b)}


def _correlation(document, samples) -> tuple[list[str], np.ndarray, str]:
    if samples:
        names = list(samples)
        matrix = np.atleast_2d(np.corrcoef(np.stack([samples[n] for n in names])))
        return names, matrix, "posterior samples"
    names = list(document.get("free", []))
    # The covariance the fit's std come from (the robust one, where it says so).
    key = (document.get("uncertainty") or {}).get("std")
    if key in document:
        covariance = np.asarray(document[key], float)
        scale = np.sqrt(np.clip(np.diag(covariance), 1e-300, None))
        matrix, where = covariance / np.outer(scale, scale), f"least squares ({key!r})"
    else:
        matrix, where = np.asarray(document.get("correlation", []), float), "least squares"
    if matrix.shape != (len(names), len(names)):
        return [], np.zeros((0, 0)), "none in MODEL.json"
    return names, matrix, where
