"""A fitted model's account: covariances, per-trial metrics and the substep check, warnings."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from diffsim import SimulationError

from .. import _metrics, _selection
from .._data import TrialData
from .._parameters import Parameterisation
from .._result import ModelFit
from .._traces import fit_trace
from ..bayes._log_posterior import FitProblem
from . import _covariance, _heterogeneity
from ._output_error import OutputErrorFit, TrialProblem, predict_ends, split


def check_finite(fit: OutputErrorFit, param: Parameterisation, data, where: str):
    """`SimulationError` naming the trial, the time and the parameters if a segment's simulation
    at `fit.x` is not finite (the fit's residuals replace such samples by a huge finite value,
    so the solver rejects steps into them; at a start or an optimum it is no fit at all)."""
    for t, b in zip(data, fit.blocks, strict=True):
        position = np.asarray(b.position)
        bad = ~np.isfinite(position)
        if not bad.any():
            continue
        segment, j = np.argwhere(bad)[0]
        ticks = position.shape[1] - 1
        sample = int(segment) * ticks + int(j)
        values = param.values(fit.x[: len(param.free)])
        named = ", ".join(f"{n}={v:g}" for n, v in values.items())
        raise SimulationError(
            f"trial {t.name!r}: the simulation diverged at t = {sample * t.sample_period:.6g} s "
            f"(sample {sample}) {where}, with {named}; more substeps, or a start nearer the "
            "data, may avoid it"
        )


def _covariances(fit: OutputErrorFit, param: Parameterisation, dof: int, names: list[str]):
    """Gauss-Newton and robust (HAC) covariances of the free physical parameters, the Fisher
    information in scale-free coordinates, and what the robust estimator used."""
    k = len(param.free)
    d = param.jacobian(fit.x[:k]) if k else np.zeros(0)
    to_physical = np.outer(d, d)
    plain = _covariance.gauss_newton(fit.hessian, fit.cost, dof)[:k, :k] * to_physical
    hac, lags = _covariance.robust(fit.hessian, fit.blocks, k)
    jackknife, segments = _covariance.segment_jackknife(fit.hessian, fit.blocks, k)
    robust = _covariance.widened(hac, jackknife)
    safe = np.where(d != 0, d, 1.0)
    method = {
        "estimator": "hac+segment_jackknife",
        "std": "covariance_robust",
        "covariance": "Gauss-Newton sigma^2 (J^T J)^-1, white residuals assumed",
        "covariance_robust": "HAC sandwich H^-1 Omega H^-1 (Parzen kernel, per-trial "
        "bandwidth from Sokal's automatic window of the influence series), each parameter's "
        "variance raised to the delete-one-segment jackknife's where that is larger, the HAC "
        "correlations kept (tests/test_interval_coverage.py measures why)",
        "bandwidth": dict(zip(names, lags, strict=True)),
        "jackknife_segments": segments,
    }
    fisher = fit.hessian[:k, :k] / np.outer(safe, safe)
    return plain, robust * to_physical, fisher, method, (jackknife * to_physical, hac * to_physical)


def summarise(model, param, problems, layout, fit, data, start, fixed) -> ModelFit:
    """The `ModelFit` of an output-error optimum."""
    shared, parts = split(fit.x, param, layout)
    values = param.values(shared)
    n_data = sum(len(t) for t in data)
    n_total = int(fit.x.size)
    plain, cov, fisher, method, jackknife = _covariances(
        fit, param, n_data - n_total, [t.name for t in data]
    )
    std_free = np.sqrt(np.clip(np.diag(cov), 0, None))
    denominator = np.where(std_free > 0, std_free, 1.0)
    correlation = cov / np.outer(denominator, denominator)
    std = {n: 0.0 for n in values}
    std.update(dict(zip(param.free, std_free.tolist(), strict=True)))
    trials = [
        trial_report(t, p, np.asarray(b.position), z)
        for t, p, b, z in zip(data, problems, fit.blocks, parts, strict=True)
    ]
    rss = float(sum(np.sum(np.square(r["_errors"])) for r in trials))
    for r in trials:
        r.pop("_errors")
    warnings = _selection.identifiability_warnings(param.free, correlation, fisher)
    names = [t.name for t in data]
    warnings += _heterogeneity.check(fit.hessian, fit.blocks, param, np.asarray(fit.x), names)
    if "stribeck_velocity" in param.free:
        i = param.free.index("stribeck_velocity")
        if std_free[i] > 0.5 * values["stribeck_velocity"]:
            warnings.append(
                "stribeck_velocity is not identifiable from these data (std "
                f"{std_free[i]:.3g} > half its value): excite lower velocities"
            )
    if not fit.success:
        warnings.append(f"the {model} fit did not converge: {fit.message}")
    return ModelFit(
        friction=model,
        names=param.free,
        values=values,
        std=std,
        covariance=plain,
        correlation=correlation,
        fixed=dict(fixed),
        start={n: float(v) for n, v in start.items()},
        trials=trials,
        criteria=_selection.information_criteria(rss, n_data, n_total),
        warnings=warnings,
        optimiser={"method": "levenberg_marquardt", "status": fit.message,
                   "success": fit.success, "iterations": fit.steps, "cost": float(fit.cost)},
        problem=FitProblem(param, tuple(problems), layout, np.asarray(fit.x)),
        covariance_robust=cov,
        uncertainty=method,
        covariance_jackknife=jackknife[0],
        covariance_hac=jackknife[1],
    )  # fmt: skip


def substep_shift(fit: OutputErrorFit, problem: TrialProblem, blocks, fine, z) -> np.ndarray:
    """The move of x [n] that refitting at twice the substeps would make because of this
    trial, by one Gauss-Newton step from the optimum: -H^+ J^T dr, dr the change of the
    trial's residual rows (samples and continuity gaps) when its segments are simulated at
    twice the substeps (`fine`: positions and end velocities). The integrator is first order,
    so the fit's own discretisation error moves x by about twice this."""
    n = fit.x.size
    position, end = (np.asarray(a) for a in fine)
    coarse = np.asarray(blocks.position)
    residuals = np.asarray(blocks.residuals)
    samples = coarse.shape[1]
    change = np.zeros(residuals.shape)
    change[:, :samples] = (position - coarse) * np.asarray(problem.weight)
    # Gaps: (segment k's end - segment k + 1's start) x weight; only the ends change.
    wq, wv = float(problem.continuity_position), float(problem.continuity_velocity)
    change[:-1, samples] = (position[:-1, -1] - coarse[:-1, -1]) * wq
    starts = np.asarray(
        jax.tree.map(np.asarray, problem).nuisance(np.asarray(z))["initial_velocity"]
    )
    end_coarse = residuals[:-1, samples + 1] / wv + starts[1:]
    change[:-1, samples + 1] = (end[:-1] - end_coarse) * wv
    change = np.where(np.isfinite(change), change, 0.0)
    g = np.zeros(n + 1)
    np.add.at(
        g, np.asarray(blocks.columns), np.einsum("krp,kr->kp", np.asarray(blocks.blocks), change)
    )
    return -np.linalg.lstsq(fit.hessian, g[:n], rcond=1e-12)[0]


def trial_report(t: TrialData, problem: TrialProblem, segments, z) -> dict:
    """Metrics and trace of one trial from its simulated segments."""
    nuisance = jax.tree.map(np.asarray, problem).nuisance(np.asarray(z))  # numpy, no dispatch
    offset = float(nuisance["position_offset"])
    predicted = _unsegment(segments, len(t)) + offset
    noise = float(problem.noise)
    return {
        "name": t.name,
        "kind": t.kind,
        "samples": len(t),
        "segments": problem.segments,
        "gravity": t.gravity,
        "start": t.start,
        "initial_position": float(nuisance["initial_position"][0]),
        "initial_velocity": float(nuisance["initial_velocity"][0]),
        "position_offset": offset,
        **({"delay": float(nuisance["delay"])} if problem.delay else {}),
        "metrics": _metrics.fit_metrics(t.position, predicted, noise),
        "_errors": (t.position - predicted) / noise,
        "trace": fit_trace(t.position, predicted, t.sample_period),
    }


def substep_check(
    fit: OutputErrorFit, problem: FitProblem, reports, std=None
) -> tuple[list[dict], dict[str, float]]:
    """`reports` with each trial's `substep_sensitivity` (the RMS change of its simulated
    position, in noise std, at twice the substeps) and, given the parameters' `std`, its
    `substep_bias` (name -> the bias the step puts on it, in std; `substep_shift`) and
    `substep_bias_relative` (the same as a share of the parameter's value); and the
    step's bias on each free parameter from all trials together (name -> the estimate minus its
    limit at a vanishing step, physical units: -2 x the move of a refit at twice the substeps,
    Richardson's estimate for a first-order step; empty without `std`). One simulation at twice the substeps, for the chosen
    model only."""
    param, layout = problem.param, problem.layout
    fine = predict_ends(
        fit.x, param, problem.problems, dataclasses.replace(layout, substeps=2 * layout.substeps)
    )
    shared, parts = split(fit.x, param, layout)
    slope = param.jacobian(shared) if len(param.free) else np.zeros(0)
    values = param.values(shared)
    out, total = [], np.zeros(len(param.free))
    for r, p, b, f, z in zip(reports, problem.problems, fit.blocks, fine, parts, strict=True):
        n = r["samples"]
        change = _unsegment(f[0], n) - _unsegment(np.asarray(b.position), n)
        r = dict(r, substep_sensitivity=float(np.sqrt(np.mean(change**2))) / float(p.noise))
        if std is not None:
            shift = slope * substep_shift(fit, p, b, f, z)[: len(param.free)]
            total += shift  # the moves add: each trial's share of the gradient is its own
            r["substep_bias"] = {
                name: 2 * float(abs(d)) / std[name]
                for name, d in zip(param.free, shift, strict=True) if std.get(name, 0) > 0
            }  # fmt: skip
            # The same bias against the value: "2e+11 std" is true and unreadable where the
            # data are nearly noise-free (std ~ 0); a share of the value says what it costs.
            r["substep_bias_relative"] = {
                name: 2 * float(abs(d)) / abs(values[name])
                for name, d in zip(param.free, shift, strict=True) if values[name] != 0
            }  # fmt: skip
        out.append(r)
    # A first-order step's error halves with the step: value(h) - value(0) = -2 (move to h/2).
    bias = {} if std is None else dict(zip(param.free, (-2 * total).tolist(), strict=True))
    return out, bias


def _unsegment(rows: np.ndarray, n: int) -> np.ndarray:
    """[segments, ticks + 1] overlapping rows back to [time]."""
    rows = np.asarray(rows)
    flat = np.concatenate([rows[:, :-1].ravel(), rows[-1, -1:]])
    return flat[:n]
