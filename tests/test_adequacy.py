"""Adequacy: a free run of every trial beside the segment metrics, warnings that name the trial,
and a step judged by the bias it puts on the parameters (identify/_adequacy.py)."""

import jax
import numpy as np
import pytest

import diffsim as ds
from identify import FitOptions, identify

TRUTH = {"inertia": 1.0, "damping": 0.3, "coulomb": 1.5, "gravity": 60.0}
NOISE = 1e-3  # rad


def _swing(seed: int, q0: float, duration: float = 2.0, rate: float = 500.0) -> ds.Trial:
    """A Coulomb pendulum released from q0 (40 substeps, Gaussian noise)."""
    joint = ds.Joint(**TRUTH, friction="coulomb", terms=("gravity",))
    inputs = ds.free_swing(duration=duration, rate=rate, initial_position=q0)
    trajectory = ds.simulate(
        joint, ds.controllers.Playback(), inputs, substeps=40,
        sensor=ds.Sensor(noise_std=NOISE), key=jax.random.PRNGKey(seed),
    )  # fmt: skip
    channels = {"position": ds.Channel(np.asarray(trajectory.measured_position), "rad")}
    return ds.Trial(f"swing{seed}", "free_swing", "rotary", np.asarray(inputs.time), channels)


@pytest.fixture(scope="module")
def swings():
    return [_swing(0, 1.0)], [_swing(1, 0.6)]


@pytest.mark.slow
def test_a_right_model_runs_freely_at_the_noise_and_says_it_describes_every_trial(swings):
    fitted, held_out = swings
    # 20 substeps: at 10 the step would bias gravity by 0.7 std (3.3 at 2e-4 rad of noise).
    result = identify(fitted, friction="coulomb", validate=held_out, options=FitOptions(20))
    for report in result.chosen.trials + result.validation:
        run = report["free_run"]
        # One simulation of the whole trial from the fitted start: at the noise level, as the
        # segments are (a wrong start, offset or controller would be off by far more).
        assert run["rmse"] < 1.5 * NOISE, report["name"]
        assert run["max_error"] < 6 * NOISE
    assert result.adequacy["adequate"] and result.adequacy["inadequate"] == []
    assert "describes every trial" in result.status and result.status.startswith("converged")
    assert not [w for w in result.warnings if "swing" in w]


def test_a_wrong_model_is_named_with_its_reason_and_the_final_line_says_so(swings):
    fitted, held_out = swings
    # Viscous friction for a Coulomb pendulum: the decay is linear, not exponential.
    result = identify(fitted, friction="viscous", validate=held_out)
    report = result.chosen.trials[0]
    m = report["metrics"]
    assert m["rmse"] > 3 * m["noise_std"]  # the residual check must fire
    named = [w for w in result.warnings if w.startswith("trial 'swing0': the residual RMS")]
    assert len(named) == 1, result.warnings
    assert any(w.startswith("trial 'swing1' (validation)") for w in result.warnings)
    assert not result.adequacy["adequate"] and "swing0" in result.adequacy["inadequate"]
    assert "does NOT describe 'swing0'" in result.status
    assert result.status.startswith(result.chosen.optimiser["status"])


@pytest.mark.slow
def test_the_step_bias_estimate_predicts_the_refit_at_twice_the_substeps(swings):
    fitted, _ = swings
    coarse = identify(fitted, friction="coulomb", options=FitOptions(substeps=1, restarts=False))
    fine = identify(fitted, friction="coulomb", options=FitOptions(substeps=2, restarts=False))
    bias = coarse.chosen.trials[0]["substep_bias"]  # 2 |one Gauss-Newton step| / std
    scatter = coarse.chosen.uncertainty["std_before_step_bias"]  # the std it is in
    step_bias = coarse.chosen.uncertainty["step_bias"]  # one trial: the same, signed
    relative = coarse.chosen.trials[0]["substep_bias_relative"]  # the bias / |value|
    for name in ("damping", "coulomb", "gravity"):
        predicted = bias[name] * scatter[name] / 2
        assert relative[name] == pytest.approx(
            2 * predicted / abs(coarse.values[name]), rel=1e-9
        ), name
        assert abs(step_bias[name]) == pytest.approx(2 * predicted, rel=1e-9), name
        # The reported std holds the bias: 1.96 std = hypot(1.96 scatter, bias).
        assert 1.96 * coarse.std[name] >= abs(step_bias[name]), name
        moved = abs(fine.values[name] - coarse.values[name])
        # The linearised refit matches the actual one where the move is a few std (it is
        # first order in the move); where it is under a std, it need only be small as well.
        if moved > 2 * scatter[name]:
            assert predicted == pytest.approx(moved, rel=0.3), name
        else:
            assert predicted < 3 * scatter[name], name
    assert max(bias.values()) > 1  # one substep at 500 Hz is too coarse for this pendulum
    coarse_warning = [w for w in coarse.warnings if "the simulation step is too coarse" in w]
    assert len(coarse_warning) == 1 and "% of its value)" in coarse_warning[0], coarse.warnings
    assert "step too coarse" in coarse.status
