"""MODEL.json from an `IdentifyResult`: what `diffsim.load_model` and `diffsim simulate` read,
with the fit's uncertainty, per-trial metrics and the optimiser's account beside it."""

from __future__ import annotations

from typing import Any

import numpy as np

from diffsim._files import jsonable
from diffsim._units import parameter_unit
from diffsim.documents.model import VERSION

from ._result import IdentifyResult

Z95 = 1.959963984540054  # the normal 97.5 % quantile: ci95 = value +- Z95 std


def result_document(result: IdentifyResult) -> dict[str, Any]:
    """MODEL.json: readable by `diffsim.load_model` and `diffsim simulate`."""
    fit = result.chosen
    identifiable = _identifiable(fit)
    parameters = {}
    for name, value in fit.values.items():
        std = fit.std[name]
        entry = {
            "value": value,
            "unit": parameter_unit(name, result.joint, result.per_unit_inertia),
            "std": std,
            "ci95": [value - Z95 * std, value + Z95 * std],
        }
        if fit.bootstrap and name in fit.bootstrap:
            entry["bootstrap"] = dict(fit.bootstrap[name])
            boot = fit.bootstrap[name]
            entry["ci95"] = list(boot.get("ci95_with_step_bias", boot["ci95"]))
        if name in fit.fixed:
            entry["fixed"] = True
        else:
            entry["interval_method"] = fit.uncertainty.get("estimator", "hac")
        if name in identifiable:
            entry["identifiable"] = identifiable[name]
        parameters[name] = entry
    document: dict[str, Any] = {
        "version": VERSION,
        "joint": result.joint,
        "friction": fit.friction,
        "parameters": parameters,
        "free": list(fit.names),
        "correlation": np.asarray(fit.correlation).tolist(),
        "covariance": np.asarray(fit.covariance).tolist(),
        "covariance_robust": np.asarray(fit.covariance_robust).tolist(),
        "uncertainty": fit.uncertainty,
        "trials": fit.trials,
        "validation": result.validation,
        "optimiser": fit.optimiser,
        "equation_error_start": fit.start,
        "criteria": {m: f.criteria for m, f in result.fits.items()},
        "adequacy": fit.adequacy,
        "warnings": fit.warnings,
        "notes": result.notes,
        "per_unit_inertia": result.per_unit_inertia,
        "wall_time": result.wall_time,
    }
    if result.frequency_response:
        document["frequency_response"] = result.frequency_response
    if result.controller is not None:
        document["controller"] = result.controller
    return jsonable(_undefined_as_null(document), strict=True)


def _undefined_as_null(node: Any) -> Any:
    """`node` with null for the numbers the document itself says are undefined: the metrics of
    a run that diverged (beside its `diverged_at`) and a Ljung-Box test of residuals too short
    or all zero. Any other NaN or inf is a number gone wrong: it stays, and `write_json`
    refuses it naming the field (exit 2), where a null would hide it."""
    if isinstance(node, list | tuple):
        return [_undefined_as_null(v) for v in node]
    if not isinstance(node, dict):
        return node
    out = {k: _undefined_as_null(v) for k, v in node.items()}
    if "diverged_at" in out:
        out.update({k: None for k, v in out.items() if k != "diverged_at" and _nan(v)})
    if isinstance(out.get("ljung_box"), dict):
        out["ljung_box"] = {k: None if _nan(v) else v for k, v in out["ljung_box"].items()}
    return out


def _nan(value: Any) -> bool:
    return isinstance(value, float | np.floating) and not np.isfinite(value)


IDENTIFIABLE_CORRELATION = 0.99


def _identifiable(fit) -> dict[str, bool]:
    """name -> whether the data pin each free parameter down: not when its estimate correlates
    with another's beyond 0.99 in magnitude (static and stribeck_velocity at -0.996: the data
    tell only a combination of the two), nor when its std exceeds half its magnitude."""
    corr = np.asarray(fit.correlation, dtype=float)
    out = {}
    for i, name in enumerate(fit.names):
        others = np.delete(np.abs(corr[i]), i) if corr.size else np.zeros(0)
        tied = bool(others.size and np.nanmax(others) > IDENTIFIABLE_CORRELATION)
        vague = fit.std[name] > 0.5 * abs(fit.values[name]) and name not in (
            "offset",
            "gravity_angle",
        )
        out[name] = not (tied or vague)
    return out
