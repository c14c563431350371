"""Trials that disagree (`identify.lsq._heterogeneity`): Cochran's Q of each trial's own estimate
against the joint one warns at its stated false-alarm rate, names the parameter and the trials
when one trial's damping differs, and stays quiet on trials of one joint."""

import numpy as np
import pytest

from identify.lsq._heterogeneity import ALPHA, TrialEstimates, disagreements

from ._monte_carlo import coverage_bounds


def _identity(i, shifts):
    return np.asarray(shifts), np.ones(len(shifts))


def test_false_alarm_rate_is_at_most_alpha():
    """Per-trial estimates that agree (Gaussian about one value, the joint estimate their
    inverse-variance mean): the family-wise alarm rate over 3 parameters is at most ALPHA."""
    rng = np.random.default_rng(0)
    runs, alarms = 1000, 0
    for _ in range(runs):
        variance = rng.uniform(0.5, 2.0, (4, 3))
        estimate = rng.standard_normal((4, 3)) * np.sqrt(variance)
        joint = np.sum(estimate / variance, 0) / np.sum(1 / variance, 0)
        found = disagreements(
            TrialEstimates(estimate - joint, variance), ["a", "b", "c"], list("wxyz"), _identity
        )
        alarms += bool(found)
    rate = alarms / runs
    low, high = coverage_bounds(ALPHA, runs, k=4.0)
    # Bonferroni bounds the family-wise rate by ALPHA (and is near it for independent tests).
    assert rate <= high
    assert rate >= 0.5 * ALPHA  # not so conservative that it never fires


def test_one_trial_apart_is_named():
    variance = np.full((3, 2), 1.0)
    shift = np.array([[0.1, -0.2], [0.3, 0.1], [6.0, 0.0]])
    (found,) = disagreements(TrialEstimates(shift, variance), ["damping", "coulomb"],
                             ["a", "b", "c"], _identity)  # fmt: skip
    assert found.name == "damping" and found.trials == ("a", "b", "c") and found.dof == 2
    assert found.q == pytest.approx(0.01 + 0.09 + 36.0)


def test_a_trial_that_does_not_determine_a_parameter_is_left_out():
    shift = np.array([[0.0], [np.nan], [0.0]])
    variance = np.array([[1.0], [np.nan], [1.0]])
    assert disagreements(TrialEstimates(shift, variance), ["gravity"], list("abc"), _identity) == []


FIX = {"inertia": 1.0}  # a free swing tells only ratios to it


def _swings(dampings, seed=0):
    import diffsim

    trials = []
    for i, damping in enumerate(dampings):
        model = diffsim.parse_model(
            {
                "version": 1,
                "joint": "rotary",
                "friction": "coulomb",
                "parameters": {
                    "inertia": {"value": 1.0},
                    "damping": {"value": damping},
                    "coulomb": {"value": 0.2},
                    "gravity": {"value": 20.0},
                },
                "sensor": {"resolution": 0.0, "noise_std": 1e-4},
            }
        )
        (trial,) = diffsim.synthetic_recording(
            model,
            ["free_swing"],
            seed=10 * seed + i,
            options={"duration": 2.5, "initial_position": 1.0 + 0.1 * i},
        ).trials
        trials.append(diffsim._recording.Trial(f"release_{i}", trial.kind, trial.joint,
                                               trial.time, trial.channels, trial.metadata))  # fmt: skip
    return trials


def test_releases_with_different_damping_warn_and_alike_ones_do_not():
    import identify

    apart = identify.identify(_swings([0.3, 0.3, 0.45]), friction="coulomb", fix=FIX).chosen
    named = [w for w in apart.warnings if w.startswith("the trials disagree about damping")]
    assert len(named) == 1 and "release_2" in named[0], apart.warnings
    alike = identify.identify(_swings([0.3, 0.3, 0.3]), friction="coulomb", fix=FIX).chosen
    assert not [w for w in alike.warnings if "trials disagree" in w], alike.warnings
