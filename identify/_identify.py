"""identify(trials, friction=...) -> IdentifyResult: one joint, one parameter set, all trials.

The pipeline, per friction model:

1. equation error (IDIM-LS, `_equation_error`) on all trials gives the starting values, over
   which a user's guesses (`start=`) go (`_starts`);
2. output error (`_output_error`) refines them by Levenberg-Marquardt on the simulated
   positions of all trials at once, with per-trial nuisance terms (initial states, segment
   states for multiple shooting, sensor offsets, optional input delays); with
   `FitOptions.multistart` also from a space-filling set of starts in one batched solve; a
   model that nests a simpler one fitted before it (Stribeck > Coulomb > viscous, under
   `friction="auto"`, and a lone Stribeck fit from a Coulomb fit made for it) also from that
   one's optimum, so it never ends with a higher cost; a Stribeck fit is restarted along
   `stribeck_velocity` until no restart lowers the cost (`_multistart`). Under "auto" (and for
   a lone Stribeck fit's Coulomb start) viscous and Coulomb run in the Stribeck fit's compiled
   program with the terms they lack held (`_shared`): one compile for the three, each fit the
   same as in its own program. A simulation that diverges at the start or at the optimum is an
   error;
3. a covariance robust to autocorrelated residuals (a HAC sandwich, `_covariance`), mapped to
   physical units by the chain rule of the transforms, gives standard deviations, 95 %
   intervals and correlations; the Gauss-Newton sigma^2 (J^T J)^-1 is reported beside it
   (`_summary`);
4. with `friction="auto"` every model is fitted and the least BIC chosen (`_selection`);
5. with `bootstrap=B`, the chosen model's intervals come from a residual bootstrap
   (`_bootstrap`: B synthetic data sets refitted by the same estimator), which holds where
   the linearisation of step 3 does not (stick-slip fits); the covariances are kept;
6. the chosen model's adequacy (`_adequacy`): a free run of every trial, fitted and
   validation, and warnings naming the trials it does not describe.

Chirps (open-loop trials with a torque) also get a frequency-response fit, reported alongside.
`validate` trials are simulated with the identified parameters (only their initial states
fitted) and scored with the same metrics.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from diffsim import InputError, SimulationError, Trial
from diffsim.documents.model import terms_for

from . import _adequacy, _selection
from ._data import TrialData, check_joint, local_states, noise_scale, trial_data
from ._data import window as cut
from ._options import FitOptions
from ._parameters import check_physical, parameterise, physical_names
from ._release import released
from ._result import IdentifyResult as IdentifyResult
from ._result import ModelFit as ModelFit
from ._traces import response_trace
from .bayes._log_posterior import FitProblem
from .initial._frequency_response import fit_first_order, frequency_response
from .initial._starts import DIP, NESTS, check_start, nested_start, start_values
from .lsq import _bootstrap, _multistart, _shared
from .lsq._covariance import with_step_bias
from .lsq._output_error import Layout, TrialProblem, fit_output_error, split, trial_problem
from .lsq._summary import check_finite, substep_check, summarise, trial_report

MODELS = ("viscous", "coulomb", "stribeck", "lugre")
_FTOL = 1e-6  # relative cost decrease below which a Levenberg-Marquardt step counts as none


def identify(
    trials: Sequence[Trial],
    *,
    friction: str,
    fix: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    start: Mapping[str, float] | None = None,
    validate: Sequence[Trial] = (),
    window: tuple[float | None, float | None] | None = None,
    delay: bool = False,
    options: FitOptions | None = None,
    bootstrap: int = 0,
    bootstrap_block: float | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> IdentifyResult:
    """Identify one joint from one or more trials, jointly.

    Args:
        trials: recorded trials of the same joint (chirps, free swings, closed-loop runs...).
        friction: "viscous", "coulomb", "stribeck", "lugre", or "auto" (least BIC).
        fix: parameters held at given values (SI units).
        bounds: (low, high) of parameters kept inside by a scaled logistic.
        start: starting guesses (SI units) of free parameters, over the equation-error ones.
        validate: trials scored with the identified model, not fitted.
        window: (start, end) [s from each trial's first sample] of the samples fitted
            (validation trials too); None for either end keeps it.
        delay: fit an input delay per open-loop trial with a recorded torque (the torque acts
            `delay` [s] after its time stamp; within +-64 samples), reported per trial.
        options: how the fit is solved (`FitOptions`: substeps, segments, iterations, starts;
            None: the defaults).
        bootstrap: B > 0 replaces the chosen model's std and ci95 by those of a residual
            bootstrap of B refits (`_bootstrap`; 8 refits, with restarts, take about 4 fits'
            time) and reports its bias estimate; 0 keeps the HAC intervals.
        bootstrap_block: the bootstrap's block length [s]; None: each trial's HAC bandwidth.
        seed: of the bootstrap's resampling and of the multistart's Sobol set.
        progress: called with a short description as each stage starts.

    Returns:
        The chosen model, every fitted model, metrics, adequacy and warnings (the library
        prints nothing).

    Raises:
        InputError: options or trials that cannot be used (naming the parameter or trial).
        SimulationError: a simulation diverged at the fit's start or optimum (time, values).

    Note: run with float64 enabled (`jax.config.update("jax_enable_x64", True)`).
    """
    started = time.perf_counter()
    say = progress or (lambda stage: None)
    options = options or FitOptions()
    if not jnp.zeros(()).dtype == jnp.float64:
        raise RuntimeError('identify needs float64: jax.config.update("jax_enable_x64", True)')
    _check(friction, fix, bounds, start, bootstrap, bootstrap_block, delay)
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
    notes = _notes(data, fix or {})
    response = {}
    for t in data:
        if t.torque is not None and not t.closed_loop and t.kind == "chirp":
            say(f"frequency response of {t.name}")
            response[t.name] = _chirp_response(t)
    fits = {}
    # auto: viscous and Coulomb run in the Stribeck fit's program; a lone Stribeck fit starts
    # from a Coulomb fit run there too (`_shared`).
    share = friction in ("auto", _shared.HOST)
    setup = _Setup(joint, dict(fix or {}), dict(bounds or {}), dict(start or {}), options, delay,
                   seed, share)  # fmt: skip
    models = MODELS if friction == "auto" else (friction,)
    known = {n for m in models for n in _names(m, data, joint)}
    unknown = sorted(set(setup.start) - known)
    if unknown:
        raise InputError(
            f"start {unknown[0]}: no parameter of the {friction} fit of these trials "
            f"(they have: {', '.join(sorted(known))})",
            parameter="start",
        )
    starts = _nested_start(friction, data, setup, say)
    for model in models:
        say(f"fitting {model} friction")
        nested = fits.get(NESTS.get(model, ""), starts.get(NESTS.get(model, "")))
        fits[model] = _fit_model(model, data, setup, nested=nested)
    chosen = fits[_selection.choose({m: f.criteria for m, f in fits.items()})]
    # What was done to the recorded trials (resampled, cut at a release) or left unused.
    trial_notes = [n for t in data + held_out for n in t.notes]
    chosen = dataclasses.replace(chosen, warnings=[*trial_notes, *chosen.warnings])
    if bootstrap:
        if bootstrap_block is None:
            blocks = [max(1, b) for b in chosen.uncertainty["bandwidth"].values()]
        else:
            blocks = [max(1, round(bootstrap_block / t.sample_period)) for t in data]
        chosen = _bootstrapped(chosen, data, blocks, bootstrap, seed, options, say)
    chosen = _substeps(chosen, setup, data)
    validation = []
    for t in held_out:
        say(f"validating on {t.name}")
        validation.append(_validate(chosen, t, setup))
    say("free runs of the trials")
    chosen, validation = _adequacy.assess(chosen, data, held_out, validation, options.substeps)
    fits[chosen.friction] = chosen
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


def _check(friction, fix, bounds, start, bootstrap, bootstrap_block, delay) -> None:
    """`InputError` naming the argument for what no fit can use (before any trial is read)."""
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
    check_start(dict(start or {}), dict(fix or {}))


@dataclasses.dataclass(frozen=True)
class _Setup:
    """What every model's fit shares: the joint, the user's values and the options."""

    joint: str
    fix: dict
    bounds: dict
    start: dict
    options: FitOptions
    delay: bool
    seed: int
    share: bool = False  # nested models in the Stribeck fit's compiled program (`_shared`)


def _nested_start(friction, data, setup: _Setup, say) -> dict[str, ModelFit]:
    """A lone Stribeck fit's nested start: a Coulomb fit in the Stribeck program (no compile
    of its own), whose optimum the Stribeck fit also starts from. On the shipped free swing the
    equation-error start alone ends in a basin of its own (cost 2.10e7 against Coulomb's
    3.66e5). {} where it does not apply, or where the Coulomb fit diverges (the Stribeck fit
    then starts from its own start alone, as it would have)."""
    if friction != _shared.HOST or not _shared.shareable("coulomb", setup.fix):
        return {}
    say("fitting coulomb friction (where the stribeck fit also starts)")
    try:
        return {"coulomb": _fit_model("coulomb", data, setup)}
    except SimulationError:
        return {}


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


def _problems(data, joint, options, delay, *, offsets=True) -> list[TrialProblem]:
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
                    delay and t.torque is not None and not t.closed_loop and np.ptp(t.torque) > 0
                ),
            )
        )
    return problems


def _layout(model, joint, data, options, problems, fixed=()) -> Layout:
    gravity = any(t.gravity for t in data)
    sizes = tuple(p.nuisance_size for p in problems)
    return Layout(model, joint, options.substeps, sizes, gravity, terms_for(fixed))


def _names(model, data, joint) -> tuple[str, ...]:
    """The physical parameters a fit of `model` to `data` touches (free or fixed)."""
    torque = any(t.forced for t in data)
    return physical_names(model, joint=joint, torque=torque, gravity=any(t.gravity for t in data))


def _fit_model(model, data, setup: _Setup, nested=None) -> ModelFit:
    names = _names(model, data, setup.joint)
    fix, options = setup.fix, setup.options
    always = {} if any(t.forced for t in data) or "inertia" in fix else {"inertia": 1.0}
    for name in fix:
        if name not in names:
            always[name] = fix[name]  # a term the model does not free, set by the user
    fixed = {**always, **fix}
    # Under friction="auto" a guess of `static` is for the models that have one.
    given = {n: v for n, v in setup.start.items() if n in names}
    start = start_values(model, names, data, fixed, options.cutoff, given)
    param = parameterise(names, start, fix=fix, bounds=setup.bounds, always_fixed=always)
    problems = tuple(_problems(data, setup.joint, options, setup.delay))
    layout = _layout(model, setup.joint, data, options, problems, fixed)
    x0 = np.concatenate([param.internal(start), np.zeros(sum(layout.sizes))])
    program = _program(param, problems, layout, data, setup)
    solver = {"rtol": _FTOL, "atol": options.tolerance, "max_steps": options.max_steps}

    def solve(x, steps=options.max_steps):
        return program.solve(x, **dict(solver, max_steps=steps))

    # One evaluation (no step) first: a start where the simulation diverges is no fit at all.
    check_finite(solve(x0, 0), param, data, "at the fit's start")
    fit, restarts = solve(x0), []
    if options.multistart:
        starts = _multistart.sobol_starts(param, x0, options.multistart, seed=setup.seed)
        fit, log = _multistart.batched(fit, starts, lambda s: program.solve_batch(s, **solver))
        restarts.append(log)
    if nested is not None and nested.problem is not None:
        fit = _from_nested(solve, fit, param, start, nested, restarts)
    washboard = [n for n in _multistart.WASHBOARD if n in param.free]
    if washboard and options.restarts and not _searched(nested, washboard, restarts):
        fit, log = _multistart.descend(solve, fit, param, washboard)
        restarts += log
    check_finite(fit, param, data, "at the optimum")
    summary = summarise(model, param, problems, layout, fit, data, start, fixed)
    summary.optimiser["restarts"] = restarts
    return dataclasses.replace(summary, x0=x0)


def _program(param, problems, layout, data, setup: _Setup) -> _shared.Program:
    """Where a fit of `layout.friction` runs: the Stribeck fit's program if it nests in it and
    `setup.share`, else its own."""
    share = setup.share and _shared.shareable(layout.friction, setup.fix)
    names = _names(_shared.HOST, data, setup.joint) if share else None
    return _shared.program(param, problems, layout, host_names=names, bounds=setup.bounds)


def _substeps(fit: ModelFit, setup: _Setup, data) -> ModelFit:
    """The chosen fit's trial reports with the step's effect on them (`substep_check`), and
    its std and intervals widened by the step's bias (`_covariance.with_step_bias`)."""
    p = fit.problem
    options = setup.options
    program = _program(p.param, p.problems, p.layout, data, setup)  # the fit's own program
    at = program.solve(p.x, rtol=_FTOL, atol=options.tolerance, max_steps=0)
    trials, bias = substep_check(at, p, fit.trials, fit.std)
    std = dict(fit.std) | {n: with_step_bias(fit.std[n], abs(b)) for n, b in bias.items()}
    boot = {}
    for name, entry in (fit.bootstrap or {}).items():
        value, (low, high) = fit.values[name], entry["ci95"]
        b = abs(bias.get(name, 0.0))
        boot[name] = dict(entry, ci95_with_step_bias=[value - math.hypot(value - low, b),
                                                      value + math.hypot(high - value, b)])  # fmt: skip
    uncertainty = dict(fit.uncertainty, estimator=fit.uncertainty["estimator"] + "+step_bias")
    uncertainty["step_bias"] = bias
    uncertainty["std"] = (
        f"{uncertainty['std']}, with the step_bias in quadrature (Z95 s' = hypot(Z95 s, bias))"
    )
    uncertainty["std_before_step_bias"] = dict(fit.std)
    return dataclasses.replace(
        fit, trials=trials, std=std, uncertainty=uncertainty, bootstrap=boot or fit.bootstrap
    )


def _searched(nested: ModelFit | None, washboard: list[str], log: list) -> bool:
    """Whether the fit kept starts at a nested optimum whose own fit already restarted along
    every washboard coordinate (LuGre from Stribeck's): a second descent along them repeats
    that search from the same place (four restarts to the iteration limit, most of `auto`'s
    time on a chirp) and cannot end above the nested cost either way."""
    if nested is None or nested.problem is None:
        return False
    free = nested.problem.param.free
    kept = any(
        r.get("accepted") and r.get("start") == nested.friction for r in log if isinstance(r, dict)
    )
    return kept and all(n in free for n in washboard)


def _from_nested(solve, fit, param, start, nested: ModelFit, log: list):
    """The better of `fit` and a fit from the optimum of the nested model; where both end
    above that optimum's cost, one from exactly the nested model (monotone: no higher)."""
    inner = nested.problem
    nuisance = inner.x[len(inner.param.free) :]
    # The dip sets static only where the nested model has none (Coulomb inside Stribeck).
    for dip in (DIP, 1.0) if "static" not in nested.values else (1.0,):
        other = solve(nested_start(param, start, nested.values, nuisance, dip))
        better = bool(other.cost < fit.cost)
        log.append({"start": nested.friction, "dip": dip, "cost": float(other.cost),
                    "accepted": better})  # fmt: skip
        fit = other if better else fit
        if fit.cost <= nested.optimiser["cost"]:
            break
    return fit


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


def _validate(chosen: ModelFit, t: TrialData, setup: _Setup) -> dict:
    """Score a held-out trial: the identified parameters, only the initial states fitted."""
    options = setup.options
    names = tuple(chosen.values)
    param = parameterise(names, chosen.values, always_fixed=chosen.values)
    problems = _problems([t], setup.joint, options, setup.delay, offsets=False)
    layout = _layout(chosen.friction, setup.joint, [t], options, problems, chosen.fixed)
    fit = fit_output_error(
        np.zeros(layout.sizes[0]), param, tuple(problems), layout, rtol=_FTOL,
        atol=options.tolerance, max_steps=options.max_steps,
    )  # fmt: skip
    check_finite(fit, param, [t], "validating the identified model")
    _, parts = split(fit.x, param, layout)
    report = trial_report(t, problems[0], np.asarray(fit.blocks[0].position), parts[0])
    report.pop("_errors")
    problem = FitProblem(param, tuple(problems), layout, np.asarray(fit.x))
    return substep_check(fit, problem, [report])[0][0]
