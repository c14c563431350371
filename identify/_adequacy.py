"""Does the fitted model describe each trial? A free run per trial, and warnings naming it.

Multiple shooting restarts the simulation at every segment from a fitted state, so segment
metrics can look excellent for a model that, run freely, goes elsewhere (a real knee
pendulum: 1.3 deg RMSE over 0.5 s segments, 7.4 deg in a free run). So every fitted and
validation trial also gets a free run: one simulation from its fitted initial state over the
whole trial, through the same code as `diffsim simulate --replay` (`diffsim.replay_trial`),
closed-loop trials under their own controller. Its RMSE and fit % go into the trial's
`free_run`, and a warning names the trial when

- the free run fits below `FREE_RUN_FIT` (90 %): the issue's threshold. A trial driven open
  loop with no restoring force (no gravity, no controller) integrates every torque error into
  its position, so its free run may drift with a good model: that is said, not counted
  against the model (judge it by the segments);
- the residual RMS over the segments is above `RESIDUAL_RATIO` (3) times the trial's noise
  estimate: a model that describes the data leaves residuals at the noise (ratio 1); the
  estimate (median-based second differences, floored at the quantisation step / sqrt 12) is
  off by tens of per cent on coloured or quantised noise, which 3 leaves room for;
- the step is too coarse: `substep_sensitivity` s is the RMS change of the simulated
  position, in noise std, when the substeps are doubled (reported, not judged alone: 1.1 on
  EMPS, where the model error is 50 times the noise, matters less than 0.3 where the fit
  reaches the noise). What matters is what it does to the parameters: one Gauss-Newton step
  from the optimum on the change of the residuals gives the move dx that refitting at twice
  the substeps would make (`_summary.substep_shift`); the integrator is first order in h, so
  by Richardson's argument the fit's own discretisation error is about 2 dx. A trial whose
  step biases some parameter by more than `SUBSTEP_BIAS` (1) of that parameter's std
  (`substep_bias`, per parameter, in std) makes the reported interval miss by its own width.
  Validation trials fit no parameters and are not judged by it.

The verdict, one clause, goes beside the optimiser's status in the final line.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

import diffsim
from diffsim import controllers
from diffsim._units import role_unit

from . import _metrics
from ._data import TrialData
from ._result import ModelFit
from .lsq._output_error import joint_of
from .lsq._problem import trial_joint

FREE_RUN_FIT = 90.0  # [%] least free-run fit of a model that describes its trial
RESIDUAL_RATIO = 3.0  # most residual RMS / noise estimate
SUBSTEP_BIAS = 1.0  # most bias [std] the step may put on a parameter (2 x the refit's move)


def drifts(t: TrialData) -> bool:
    """Whether a free run of the trial integrates its errors: open loop, no restoring force."""
    return not t.closed_loop and not t.gravity


def free_run(t: TrialData, report: dict, joint: diffsim.Joint, substeps: int) -> dict:
    """RMSE, fit % and largest error of one simulation of trial `t` from the initial state
    (and sensor offset, input delay) fitted in `report`; where it diverges, the time."""
    torque = t.torque
    delay = report.get("delay", 0.0)
    if torque is not None and delay:
        time = np.arange(len(t)) * t.sample_period
        torque = np.interp(time - delay, time, torque)  # u(t - delay), held at the ends
    inputs = diffsim.trial_inputs(
        t.sample_period, reference=t.reference, torque=torque, length=len(t),
        initial_position=report["initial_position"], initial_velocity=report["initial_velocity"],
    )  # fmt: skip
    controller = (
        diffsim.controller_from_spec(t.controller) if t.closed_loop else controllers.Playback()
    )
    trajectory = diffsim.replay_trial(
        trial_joint(joint, t.gravity), controller, inputs, substeps=substeps
    )
    predicted = np.asarray(trajectory.position) + report.get("position_offset", 0.0)
    bad = ~np.isfinite(predicted)
    if bad.any():
        k = int(np.argmax(bad))
        return {"rmse": math.nan, "fit_percent": math.nan, "max_error": math.nan,
                "diverged_at": k * t.sample_period}  # fmt: skip
    return {
        "rmse": _metrics.rmse(t.position, predicted),
        "fit_percent": _metrics.fit_percent(t.position, predicted),
        "max_error": float(np.max(np.abs(t.position - predicted))),
    }


def _problems(t: TrialData, report: dict, substeps: int) -> tuple[list[str], list[str]]:
    """(what makes the model inadequate for the trial, what is only said) as warning texts."""
    name = repr(t.name) + (" (validation)" if report.get("_validation") else "")
    run, m = report["free_run"], report["metrics"]
    unit = role_unit("position", t.joint)
    bad, said = [], []
    if "diverged_at" in run:
        text = (f"trial {name}: a free run from the fitted initial state diverges at "
                f"t = {run['diverged_at']:.6g} s")  # fmt: skip
        if drifts(t):
            said.append(text + " (open loop with no restoring force: errors integrate)")
        else:
            bad.append(text)
    elif not run["fit_percent"] >= FREE_RUN_FIT:
        text = (
            f"trial {name}: a free run from the fitted initial state fits "
            f"{run['fit_percent']:.1f} % (RMSE {run['rmse']:.3g} {unit}, largest error "
            f"{run['max_error']:.3g} {unit}) against {m['fit_percent']:.1f} % over the segments"
        )
        if drifts(t):
            said.append(
                text + ": driven open loop with no restoring force, the joint integrates every "
                "torque error, so a free run drifts; judge this trial by its segments"
            )
        else:
            bad.append(text + f" (below {FREE_RUN_FIT:g} %): the model does not describe it")
    ratio = m["rmse"] / m["noise_std"] if m["noise_std"] > 0 else math.inf
    if not ratio <= RESIDUAL_RATIO:
        bad.append(
            f"trial {name}: the residual RMS is {ratio:.3g} times the noise estimate "
            f"({m['rmse']:.3g} against {m['noise_std']:.3g} {unit}): the model leaves "
            "structure that noise does not explain"
        )
    bias = report.get("substep_bias", {})
    worst = sorted(bias, key=bias.get, reverse=True)
    if worst and not bias[worst[0]] <= SUBSTEP_BIAS:
        relative = report.get("substep_bias_relative", {})
        named = ", ".join(
            f"{n} by {bias[n]:.2g} std" + (f" ({100 * relative[n]:.2g} % of its value)"
                                           if n in relative else "")
            for n in worst[:3] if bias[n] > SUBSTEP_BIAS
        )  # fmt: skip
        bad.append(
            f"trial {name}: the simulation step is too coarse: doubling the substeps moves the "
            f"simulated position by {report['substep_sensitivity']:.3g} noise std (RMS), and "
            f"the step's error biases {named} of their intervals; fit with more substeps "
            f"(now {substeps})"
        )
    return bad, said


def _reasons(t: TrialData, report: dict) -> str:
    """The failed checks of a trial report, in a few words (a drifting free run is none)."""
    run, m = report["free_run"], report["metrics"]
    out = []
    if drifts(t):
        pass
    elif "diverged_at" in run:
        out.append("free run diverges")
    elif not run["fit_percent"] >= FREE_RUN_FIT:
        out.append(f"free-run fit {run['fit_percent']:.1f} %")
    if not m["rmse"] <= RESIDUAL_RATIO * m["noise_std"]:
        out.append(f"residual {m['rmse'] / m['noise_std']:.3g}x the noise")
    if not max(report.get("substep_bias", {}).values(), default=0.0) <= SUBSTEP_BIAS:
        out.append("step too coarse")
    return ", ".join(out)


def assess(
    fit: ModelFit,
    data: Sequence[TrialData],
    held_out: Sequence[TrialData],
    validation: Sequence[dict],
    substeps: int,
) -> tuple[ModelFit, list[dict]]:
    """`fit` with a free run in each trial report, the adequacy warnings and the verdict; the
    validation reports with theirs."""
    joint = joint_of(fit.values, fit.problem.layout)
    trials = [
        dict(r, free_run=free_run(t, r, joint, substeps))
        for t, r in zip(data, fit.trials, strict=True)
    ]
    checked = [dict(r, free_run=free_run(t, r, joint, substeps))
               for t, r in zip(held_out, validation, strict=True)]  # fmt: skip
    warnings, inadequate, drifting, reasons = list(fit.warnings), [], [], []
    pairs = [(t, r) for t, r in zip(data, trials, strict=True)]
    pairs += [(t, dict(r, _validation=True)) for t, r in zip(held_out, checked, strict=True)]
    for t, r in pairs:
        bad, said = _problems(t, r, substeps)
        warnings += bad + said
        if bad:
            inadequate.append(t.name)
            reasons.append(f"{t.name!r} ({_reasons(t, r)})")
        elif said:
            drifting.append(t.name)
    if inadequate:
        verdict = "the model does NOT describe " + ", ".join(reasons) + ": see the warnings"
    else:
        verdict = (
            f"the model describes every trial (free runs fit >= {FREE_RUN_FIT:g} %, residuals "
            f"<= {RESIDUAL_RATIO:g}x the noise, step fine enough)"
        )
        if drifting:
            verdict = verdict[:-1] + "; free runs drift on open-loop " + ", ".join(
                map(repr, drifting)) + ")"  # fmt: skip
    adequacy = {
        "adequate": not inadequate,
        "verdict": verdict,
        "inadequate": inadequate,
        "drifting": drifting,
        "thresholds": {
            "free_run_fit_percent": FREE_RUN_FIT,
            "residual_ratio": RESIDUAL_RATIO,
            "substep_bias_std": SUBSTEP_BIAS,
        },  # fmt: skip
    }
    fit = dataclasses.replace(fit, trials=trials, warnings=warnings, adequacy=adequacy)
    return fit, checked
