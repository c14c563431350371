"""identify(trials, friction=...) -> IdentifyResult: one joint, one parameter set, all trials.

The pipeline, per friction model:

1. equation error (IDIM-LS, `_equation_error`) on all trials gives the starting values;
2. output error (`_output_error`) refines them by Levenberg-Marquardt on the simulated
   positions of all trials at once, with per-trial nuisance terms (initial states, segment
   states for multiple shooting, sensor offsets, optional input delays); a Stribeck fit is
   restarted along `stribeck_velocity` until no restart lowers the cost (`_multistart`, a
   safety net against neighbouring local minima: since the integrator locates friction
   reversals they are rare), and under `friction="auto"` also started from the Coulomb optimum;
3. a covariance robust to autocorrelated residuals (a HAC sandwich, `_covariance`), mapped to
   physical units by the chain rule of the transforms, gives standard deviations, 95 %
   intervals and correlations; the Gauss-Newton sigma^2 (J^T J)^-1 is reported beside it;
4. with `friction="auto"` every model is fitted and the least BIC chosen (`_selection`);
5. with `bootstrap=B`, the chosen model's intervals come from a residual bootstrap
   (`_bootstrap`: B synthetic data sets refitted by the same estimator), which holds where
   the linearisation of step 3 does not (stick-slip fits); the covariances are kept.

Chirps (open-loop trials with a torque) also get a frequency-response fit, reported alongside.
`validate` trials are simulated with the identified parameters (only their initial states
fitted) and scored with the same metrics.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import diffsim
from diffsim import InputError, Trial

from . import _metrics, _selection
from ._data import TrialData, check_joint, local_states, noise_scale, trial_data
from ._data import window as cut
from ._parameters import Parameterisation, check_physical, parameterise, physical_names
from ._release import released
from ._traces import fit_trace, response_trace
from .bayes._log_posterior import FitProblem
from .initial._equation_error import default_cutoff, equation_error, speed_noise
from .initial._frequency_response import fit_first_order, frequency_response
from .lsq import _bootstrap, _covariance, _heterogeneity, _multistart
from .lsq._output_error import (
    Layout,
    OutputErrorFit,
    TrialProblem,
    fit_output_error,
    predict,
    split,
    trial_problem,
)

MODELS = ("viscous", "coulomb", "stribeck", "lugre")
_FTOL = 1e-6  # relative cost decrease below which a Levenberg-Marquardt step counts as none
# A model that contains another (Stribeck is Coulomb at static = coulomb) also starts from
# that one's optimum, when it was fitted first (--friction auto): it can then fit no worse.
_NESTS = {"stribeck": "coulomb"}
_DIP = 1.1  # static / coulomb of the nested start (at 1 stribeck_velocity would be inert)


@dataclasses.dataclass(frozen=True)
class ModelFit:
    """One friction model fitted to the trials."""

    friction: str
    names: tuple[str, ...]  # free physical parameters
    values: dict[str, float]  # every physical parameter the model uses (free and fixed)
    std: dict[str, float]  # from covariance_robust
    covariance: np.ndarray  # [free, free], physical units: Gauss-Newton sigma^2 (J^T J)^-1
    correlation: np.ndarray  # of covariance_robust
    fixed: dict[str, float]
    start: dict[str, float]  # equation-error values the fit started from
    trials: list[dict]
    criteria: dict[str, float]
    warnings: list[str]
    optimiser: dict[str, Any]
    # The optimum and its layout, where `identify.sample_posterior` starts its chain.
    problem: FitProblem | None = dataclasses.field(default=None, repr=False, compare=False)
    # Robust to autocorrelated residuals (`_covariance.robust`); what std and ci95 use.
    covariance_robust: np.ndarray | None = None
    uncertainty: dict = dataclasses.field(default_factory=dict)  # which estimator, bandwidths
    # The delete-one-segment jackknife (`_covariance.segment_jackknife`) and the HAC alone,
    # physical units; covariance_robust is the HAC widened to the jackknife (`widened`).
    covariance_jackknife: np.ndarray | None = None
    covariance_hac: np.ndarray | None = None
    # Where the fit started (unconstrained, nuisance zero), where bootstrap refits start.
    x0: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)
    # name -> {std, bias, corrected, ci95} of the residual bootstrap (`_bootstrap`), if run.
    bootstrap: dict[str, dict] | None = None


@dataclasses.dataclass(frozen=True)
class IdentifyResult:
    """What `identify` found; `result_document` turns it into MODEL.json."""

    joint: str
    chosen: ModelFit
    fits: dict[str, ModelFit]
    validation: list[dict]
    frequency_response: dict[str, dict]
    controller: dict | None
    notes: list[str]
    wall_time: float
    # No trial applies a torque: the inertia is fixed to 1 and the torque-scaled values are
    # ratios to it (their units are per unit inertia, `diffsim._units.parameter_unit`).
    per_unit_inertia: bool = False

    @property
    def friction(self) -> str:
        return self.chosen.friction

    @property
    def values(self) -> dict[str, float]:
        return self.chosen.values

    @property
    def std(self) -> dict[str, float]:
        return self.chosen.std

    @property
    def warnings(self) -> list[str]:
        return self.chosen.warnings

    @property
    def joint_model(self) -> diffsim.Joint:
        """The identified `diffsim.Joint`."""
        return diffsim.joint_from_parameters(self.values, friction=self.friction, kind=self.joint)


@dataclasses.dataclass(frozen=True)
class _Options:
    substeps: int
    segment_duration: float
    cutoff: float | None
    max_steps: int
    tolerance: float
    restarts: bool = True
    delay: bool = False


def identify(
    trials: Sequence[Trial],
    *,
    friction: str,
    fix: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    validate: Sequence[Trial] = (),
    progress: Callable[[str], None] | None = None,
    substeps: int = 10,
    segment_duration: float = 0.5,
    cutoff: float | None = None,
    max_steps: int = 200,
    tolerance: float = 1e-2,
    window: tuple[float | None, float | None] | None = None,
    restarts: bool = True,
    bootstrap: int = 0,
    seed: int = 0,
    bootstrap_block: float | None = None,
    delay: bool = False,
) -> IdentifyResult:
    """Identify one joint from one or more trials, jointly.

    Args:
        trials: recorded trials of the same joint (chirps, free swings, closed-loop runs...).
        friction: "viscous", "coulomb", "stribeck", "lugre", or "auto" (least BIC).
        fix: parameters held at given values (SI units).
        bounds: (low, high) of parameters kept inside by a scaled logistic.
        validate: trials scored with the identified model, not fitted.
        progress: called with a short description as each stage starts.
        substeps: plant substeps per controller tick in the simulations.
        segment_duration: multiple-shooting segment length [s] for open-loop trials (short
            segments keep stick-slip from trapping the fit in a far local minimum).
        cutoff: low-pass cutoff [Hz] of the equation-error filter (default 100 Hz).
        max_steps: Levenberg-Marquardt iteration limit.
        window: (start, end) [s from each trial's first sample] of the samples fitted
            (validation trials too); None for either end keeps it.
        tolerance: Levenberg-Marquardt stops when a step moves every parameter by less than
            this many of its standard deviations (or lowers the cost by < 1e-6 of it).
        restarts: restart the solver along `stribeck_velocity` until no restart lowers the
            cost (`_multistart`, a guard against neighbouring local minima); False keeps the
            first optimum.
        bootstrap: B > 0 replaces the chosen model's std and ci95 by those of a residual
            bootstrap of B refits (`_bootstrap`; 8 refits, with restarts, take about 4 fits'
            time) and reports its bias estimate; 0 keeps the HAC intervals.
        seed: of the bootstrap's resampling.
        bootstrap_block: the bootstrap's block length [s]; None: each trial's HAC bandwidth.
        delay: fit an input delay per open-loop trial with a recorded torque (the torque acts
            `delay` [s] after its time stamp; within +-64 samples), reported per trial.

    Returns:
        The chosen model, every fitted model, metrics and warnings.

    Note: run with float64 enabled (`jax.config.update("jax_enable_x64", True)`).
    """
    started = time.perf_counter()
    say = progress or (lambda stage: None)
    if not jnp.zeros(()).dtype == jnp.float64:
        raise RuntimeError('identify needs float64: jax.config.update("jax_enable_x64", True)')
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, int) or bootstrap < 0:
        raise InputError(
            f"bootstrap {bootstrap!r}: give a whole number of refits >= 0", parameter="bootstrap"
        )
    if bootstrap == 1:
        raise InputError(
            "bootstrap 1: a spread needs at least 2 refits (100s are usual)", parameter="bootstrap"
        )
    if bootstrap_block is not None and not bootstrap_block > 0:
        raise InputError(
            f"bootstrap_block {bootstrap_block!r}: give a duration > 0 s",
            parameter="bootstrap_block",
        )
    if delay and bootstrap:
        raise InputError(
            "bootstrap with delay: the bootstrap does not resample delays yet",
            parameter=("bootstrap", "delay"),
        )
    if friction not in MODELS + ("auto",):
        raise InputError(
            f"friction {friction!r} is not one of {MODELS + ('auto',)}", parameter="friction"
        )
    check_physical(dict(fix or {}), dict(bounds or {}))
    if not trials:
        raise InputError("no trials to fit")
    data = [trial_data(t) for t in trials]
    held_out = [trial_data(t) for t in validate]
    if window is not None:
        data = [cut(t, *window) for t in data]
        held_out = [cut(t, *window) for t in held_out]
    else:  # a free swing from its release on (what is cut is said in its notes)
        data = [released(t) for t in data]
        held_out = [released(t) for t in held_out]
    joint = check_joint(data + held_out)
    options = _Options(substeps, segment_duration, cutoff, max_steps, tolerance, restarts, delay)
    notes = _notes(data, fix or {})
    response = {}
    for t in data:
        if t.torque is not None and not t.closed_loop and t.kind == "chirp":
            say(f"frequency response of {t.name}")
            response[t.name] = _chirp_response(t)
    fits = {}
    for model in MODELS if friction == "auto" else (friction,):
        say(f"fitting {model} friction")
        nested = fits.get(_NESTS.get(model, ""))
        fits[model] = _fit_model(
            model, data, joint, dict(fix or {}), dict(bounds or {}), options, nested=nested
        )
    chosen = fits[_selection.choose({m: f.criteria for m, f in fits.items()})]
    # What was done to the recorded trials (resampled, cut at a release) or left unused.
    trial_notes = [n for t in data + held_out for n in t.notes]
    chosen = dataclasses.replace(chosen, warnings=[*trial_notes, *chosen.warnings])
    fits[chosen.friction] = chosen
    if bootstrap:
        if bootstrap_block is None:
            blocks = [max(1, b) for b in chosen.uncertainty["bandwidth"].values()]
        else:
            blocks = [max(1, round(bootstrap_block / t.sample_period)) for t in data]
        chosen = _bootstrapped(chosen, data, blocks, bootstrap, seed, options, say)
        fits[chosen.friction] = chosen
    validation = []
    for t in held_out:
        say(f"validating on {t.name}")
        validation.append(_validate(chosen, t, joint, options))
    return IdentifyResult(
        joint=joint,
        chosen=chosen,
        fits=fits,
        validation=validation,
        frequency_response=response,
        controller=_shared_controller(data),
        notes=notes,
        wall_time=time.perf_counter() - started,
        per_unit_inertia=_torque_scale_unknown(data, fix or {}),
    )


def _torque_scale_unknown(data: Sequence[TrialData], fix: Mapping[str, float]) -> bool:
    return not any(t.forced for t in data) and "inertia" not in fix


def _notes(data: Sequence[TrialData], fix: Mapping[str, float]) -> list[str]:
    notes = []
    if _torque_scale_unknown(data, fix):
        notes.append(
            "no trial applies a torque, so the torque scale is unknown: inertia is fixed to 1 "
            "and every other torque parameter (damping, friction, gravity) is its ratio to "
            "the inertia"
        )
    if any(t.gravity for t in data) and any(not t.gravity for t in data):
        notes.append(
            "gravity acts only in the trials with gravity ("
            + ", ".join(t.name for t in data if t.gravity)
            + "); the others are taken to be horizontal"
        )
    return notes


def _chirp_response(t: TrialData) -> dict:
    velocity = np.gradient(t.position, t.sample_period)
    fr = frequency_response(t.torque, velocity, t.sample_period)
    measured = {"measured": response_trace(fr.frequency, fr.response, fr.coherence)}
    try:
        return fit_first_order(fr, sample_period=t.sample_period).as_dict() | measured
    except ValueError as e:
        return {"error": str(e)} | measured


def _shared_controller(data: Sequence[TrialData]) -> dict | None:
    specs = [t.controller for t in data]
    if specs[0] is None or any(s != specs[0] for s in specs):
        return None
    spec = dict(specs[0])
    spec.setdefault("sample_rate", 1.0 / data[0].sample_period)
    return spec


# -- one friction model --------------------------------------------------------------------------


def _start_values(model, names, data, fixed, cutoff) -> dict[str, float]:
    """Equation-error estimates, made physical where least squares strays."""
    free = [n for n in names if n not in fixed]
    # Rows where the joint may stick (filtered speed within 3 sigma of its noise) tell
    # nothing of F sign(dq) and drag the friction estimates: leave them out of the start.
    slow = max(
        3 * speed_noise(noise_scale(t.position, t.sample_period), t.sample_period,
                        cutoff or default_cutoff(t.sample_period))
        for t in data
    )  # fmt: skip
    ee = equation_error(data, friction=model, free=free, fixed=fixed, cutoff=cutoff, min_speed=slow)
    start = {n: v for n, v in ee.values.items() if n in names}
    speed = max(
        float(np.percentile(np.abs(np.gradient(t.position)), 90)) / t.sample_period for t in data
    )
    start.setdefault("inertia", 1.0)
    start["inertia"] = start["inertia"] if start["inertia"] > 0 else 1.0
    scale = max(abs(start.get("damping", 0.0)) * speed, 1e-3 * start["inertia"] * speed)
    for n in ("damping", "coulomb"):
        if n in names:
            start[n] = max(start.get(n, 0.0), 1e-2 * scale)
    if "static" in names:
        # static = coulomb would make stribeck_velocity inert (a zero Jacobian column):
        # start with a visible Stribeck dip.
        start["static"] = max(start.get("static", 0.0), 1.25 * start["coulomb"])
    if "stribeck_velocity" in names:
        start["stribeck_velocity"] = start.get("stribeck_velocity", 0.1 * speed)
    if model == "lugre":
        noise = min(noise_scale(t.position, t.sample_period) for t in data)
        start["bristle_stiffness"] = start["static"] / (10 * noise)
        start["bristle_damping"] = 1e-3 * math.sqrt(start["bristle_stiffness"] * start["inertia"])
    start.setdefault("offset", 0.0)
    if "gravity" in names:
        start["gravity"] = max(start.get("gravity", 0.0), 1e-3 * scale)
        start.setdefault("gravity_angle", 0.0)
    start.update(fixed)
    return start


def _problems(data, joint, options, *, offsets=True) -> list[TrialProblem]:
    problems = []
    first_gravity = next((t.name for t in data if t.gravity), None)
    for t in data:
        q, dq = local_states(t.position, t.sample_period)
        # One segment length for every trial of a rate: their segments then run in one batch.
        ticks = max(1, round(options.segment_duration / t.sample_period))
        problems.append(
            trial_problem(
                t,
                noise=noise_scale(t.position, t.sample_period),
                states=(q, dq),
                initial=(float(q[0]), float(dq[0])),
                segment_ticks=ticks,
                position_offset=offsets and t.gravity and t.name != first_gravity,
                # A delay shows only where a recorded torque drives the joint open loop.
                delay=bool(
                    options.delay
                    and t.torque is not None
                    and not t.closed_loop
                    and np.ptp(t.torque) > 0
                ),
            )
        )
    return problems


def _layout(model, joint, data, options, problems) -> Layout:
    gravity = any(t.gravity for t in data)
    return Layout(model, joint, options.substeps, tuple(p.nuisance_size for p in problems), gravity)


def _nested_start(param, start, nested: ModelFit, nuisance: np.ndarray) -> np.ndarray:
    """x from the optimum of a nested model: its shared values and nuisance, a small dip."""
    values = dict(start)
    values.update({n: v for n, v in nested.values.items() if n in values})
    if "static" in param.free and "coulomb" in values:
        values["static"] = _DIP * values["coulomb"]
    return np.concatenate([param.internal(values), nuisance])


def _fit_model(model, data, joint, fix, bounds, options, nested=None) -> ModelFit:
    torque = any(t.forced for t in data)
    gravity = any(t.gravity for t in data)
    names = physical_names(model, joint=joint, torque=torque, gravity=gravity)
    always = {} if torque or "inertia" in fix else {"inertia": 1.0}
    for name in fix:
        if name not in names:
            always[name] = fix[name]  # a term the model does not free, set by the user
    fixed = {**always, **fix}
    start = _start_values(model, names, data, fixed, options.cutoff)
    param = parameterise(names, start, fix=fix, bounds=bounds, always_fixed=always)
    problems = _problems(data, joint, options)
    layout = _layout(model, joint, data, options, problems)
    x0 = np.concatenate([param.internal(start), np.zeros(sum(layout.sizes))])

    def solve(x):
        return fit_output_error(
            x, param, tuple(problems), layout, rtol=_FTOL, atol=options.tolerance,
            max_steps=options.max_steps,
        )  # fmt: skip

    fit = solve(x0)
    restarts: list[dict] = []
    if nested is not None and nested.problem is not None:
        inner = nested.problem
        other = solve(_nested_start(param, start, nested, inner.x[len(inner.param.free) :]))
        restarts.append(
            {
                "start": nested.friction,
                "cost": float(other.cost),
                "accepted": bool(other.cost < fit.cost),
            }
        )
        fit = other if other.cost < fit.cost else fit
    washboard = [n for n in _multistart.WASHBOARD if n in param.free]
    if washboard and options.restarts:
        fit, log = _multistart.descend(solve, fit, param, washboard)
        restarts += log
    summary = _summarise(model, param, problems, layout, fit, data, start, fixed)
    summary.optimiser["restarts"] = restarts
    return dataclasses.replace(summary, x0=x0)


def _bootstrapped(fit: ModelFit, data, blocks, replicates: int, seed: int, options, say):
    """`fit` with std and intervals from a residual bootstrap of `replicates` refits."""
    problem = fit.problem
    say(f"bootstrap: 0/{replicates} refits")
    result = _bootstrap.bootstrap(
        problem.x, problem.param, problem.problems, problem.layout, data, replicates=replicates,
        block_lengths=blocks, seed=seed,
        start=fit.x0, rtol=_FTOL, atol=options.tolerance, max_steps=options.max_steps,
        restarts=options.restarts,
        progress=lambda done, total: say(f"bootstrap: {done}/{total} refits"),
    )  # fmt: skip
    summary = result.summary()
    std = dict(fit.std) | {n: s["std"] for n, s in summary.items()}
    uncertainty = dict(fit.uncertainty, estimator="bootstrap", std="bootstrap")
    uncertainty["bootstrap"] = result.document()
    warnings = list(fit.warnings)
    if result.failed or result.unconverged or result.above_truth:
        warnings.append(
            f"bootstrap: {result.failed} of {replicates} refits diverged (left out), "
            f"{result.unconverged} stopped at the iteration limit and {result.above_truth} "
            "ended above the cost of the point that made their data (kept)"
        )
    return dataclasses.replace(
        fit, std=std, bootstrap=summary, uncertainty=uncertainty, warnings=warnings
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


def _summarise(model, param, problems, layout, fit, data, start, fixed) -> ModelFit:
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
    fine = predict(
        fit.x, param, problems, dataclasses.replace(layout, substeps=2 * layout.substeps)
    )
    trials = [
        _trial_report(t, p, np.asarray(b.position), f, z)
        for t, p, b, f, z in zip(data, problems, fit.blocks, fine, parts, strict=True)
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
                   "success": fit.success, "iterations": fit.steps},
        problem=FitProblem(param, tuple(problems), layout, np.asarray(fit.x)),
        covariance_robust=cov,
        uncertainty=method,
        covariance_jackknife=jackknife[0],
        covariance_hac=jackknife[1],
    )  # fmt: skip


def _trial_report(t: TrialData, problem: TrialProblem, segments, fine, z) -> dict:
    """Metrics, trace and substep check of one trial from its simulated segments (at the fit's
    substeps and at twice as many)."""
    nuisance = jax.tree.map(np.asarray, problem).nuisance(np.asarray(z))  # numpy, no dispatch
    offset = float(nuisance["position_offset"])
    predicted = _unsegment(segments, len(t)) + offset
    noise = float(problem.noise)
    report = {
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
    change = _unsegment(fine, len(t)) + offset - predicted
    report["substep_sensitivity"] = float(np.sqrt(np.mean(change**2))) / noise
    return report


def _unsegment(rows: np.ndarray, n: int) -> np.ndarray:
    """[segments, ticks + 1] overlapping rows back to [time]."""
    rows = np.asarray(rows)
    flat = np.concatenate([rows[:, :-1].ravel(), rows[-1, -1:]])
    return flat[:n]


def _validate(chosen: ModelFit, t: TrialData, joint: str, options: _Options) -> dict:
    """Score a held-out trial: the identified parameters, only the initial states fitted."""
    names = tuple(chosen.values)
    param = parameterise(names, chosen.values, always_fixed=chosen.values)
    problems = _problems([t], joint, options, offsets=False)
    layout = _layout(chosen.friction, joint, [t], options, problems)
    fit = fit_output_error(
        np.zeros(layout.sizes[0]), param, tuple(problems), layout, rtol=_FTOL,
        atol=options.tolerance, max_steps=options.max_steps,
    )  # fmt: skip
    _, parts = split(fit.x, param, layout)
    fine = predict(
        fit.x, param, problems, dataclasses.replace(layout, substeps=2 * layout.substeps)
    )
    report = _trial_report(t, problems[0], np.asarray(fit.blocks[0].position), fine[0], parts[0])
    report.pop("_errors")
    return report
