"""The chain's invariants (`identify.bayes._posterior_checks`): the best sample fits at least as well
as least squares, medians stay about the optimum unless the posterior is multimodal; and the
posterior of a stick-slip swing fitted with the wrong friction model (issue 14's repro, shorter)
stays at the least-squares optimum."""

import dataclasses
import re

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from identify.bayes._posterior_checks import PosteriorError, best_shortfall, check_chain

NAMES = ("damping", "gravity", "noise_std.swing")
VALUES = {"damping": 0.4, "gravity": 7.0}
STD = {"damping": 0.001, "gravity": 0.004}


def _chain(centre, n=4000, seed=0):
    """Gaussian samples about `centre` (least-squares std) and their log-posterior, the mode at
    `centre` with log-posterior 0 there."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, 2))
    samples = np.column_stack(
        [
            VALUES["damping"] + STD["damping"] * (centre[0] + z[:, 0]),
            VALUES["gravity"] + STD["gravity"] * (centre[1] + z[:, 1]),
            np.full(n, 1e-4),
        ]
    )
    return samples, -0.5 * np.sum(z**2, axis=1)


def _check(samples, log_prob, optimum=0.0):
    return check_chain(
        names=NAMES,
        values=VALUES,
        std=STD,
        samples=samples,
        log_prob=log_prob,
        optimum_log_prob=optimum,
        optimum_log_prior=0.0,
        best_log_prior=0.0,
        dimensions=3,
    )


def test_a_chain_about_the_optimum_passes_quietly():
    assert _check(*_chain((0.5, -0.5))) == []


def test_a_chain_whose_best_fits_worse_is_an_error():
    samples, log_prob = _chain((0.0, 0.0))
    with pytest.raises(PosteriorError, match="drifted to a worse fit"):
        _check(samples, log_prob - 1.01 * best_shortfall(3) - 0.5)


def test_a_chain_away_from_the_optimum_and_worse_is_an_error():
    samples, log_prob = _chain((0.0, -190.0))  # issue 14: gravity 6.15 against 6.986
    with pytest.raises(PosteriorError, match="drifted to a worse fit"):
        _check(samples, log_prob, optimum=1e4)  # the optimum fits far better


def test_a_better_mode_away_from_the_optimum_is_a_warning():
    samples, log_prob = _chain((0.0, 40.0))
    (warning,) = _check(samples, log_prob + 50.0)
    assert "local one" in warning
    far, optimum = map(float, re.findall(r"\(gravity ([0-9.]+)\)", warning))
    assert far == pytest.approx(7.16, abs=0.2 * STD["gravity"]) and optimum == 7.0


def test_two_modes_are_named_in_a_warning():
    a, la = _chain((0.0, 0.0), n=2000)
    b, lb = _chain((0.0, 30.0), n=2000, seed=1)
    (warning,) = _check(np.concatenate([a, b]), np.concatenate([la, lb]))
    assert "multimodal" in warning and "50%" in warning
    near, far = map(float, re.findall(r"\(gravity ([0-9.]+)\)", warning))
    assert near == pytest.approx(7.0, abs=0.2 * STD["gravity"])
    assert far == pytest.approx(7.12, abs=0.2 * STD["gravity"])


# -- issue 14's repro, shorter: a Stribeck swing fitted with Coulomb friction -------------------

SWING = {
    "inertia": 0.27859,
    "damping": 0.4169,
    "coulomb": 0.31,
    "static": 0.52,
    "stribeck_velocity": 0.06,
    "gravity": 6.99453,
}


@pytest.fixture(scope="module")
def mismatched_swing():
    """The least-squares fit of a quantised Stribeck swing with the Coulomb model: residuals
    30 times the sensor noise (model error), so the continuity gaps' weight matters."""
    import diffsim
    import identify

    model = diffsim.parse_model(
        {
            "version": 1,
            "joint": "rotary",
            "friction": "stribeck",
            "parameters": {n: {"value": v} for n, v in SWING.items()},
        }
    )
    model = dataclasses.replace(model, sensor=diffsim.Sensor.encoder(360448))
    trials = diffsim.synthetic_recording(
        model,
        ["free_swing"],
        seed=3,
        substeps=20,
        options={"duration": 2.0, "initial_position": 1.18683},
    ).trials
    return identify.identify(trials, friction="coulomb", fix={"inertia": SWING["inertia"]}).chosen


def test_posterior_of_a_mismatched_swing_stays_at_least_squares(mismatched_swing):
    from identify import SamplerOptions
    from identify.bayes._posterior import sample_posterior

    fit = mismatched_swing
    options = SamplerOptions(walkers=16, steps=120, seed=1, nuisance="profile", predictive_draws=4)
    post = sample_posterior(fit, options=options, say=print)
    summary = post.summary()
    for name in ("damping", "coulomb", "gravity"):
        value = fit.values[name]
        assert abs(summary[name]["q50"] - value) < 3 * fit.std[name], name
    rms = fit.trials[0]["metrics"]["rmse"]
    assert summary["noise_std.free_swing"]["q50"] == pytest.approx(rms, rel=0.05)
    assert not [w for w in post.chain.warnings if w.startswith("MCMC:")]


@pytest.mark.slow
def test_continuity_gaps_weighed_at_the_sensor_noise_drift_and_are_caught(mismatched_swing):
    """The old log-posterior (gaps not divided by the residual scale) leaves the optimum; the
    chain's checks say so instead of reporting it."""
    from identify import SamplerOptions
    from identify.bayes import _mcmc
    from identify.bayes._posterior_checks import checked
    from identify.bayes._start import prepare

    fit = mismatched_swing
    names = tuple(t["name"] for t in fit.trials)
    options = SamplerOptions(walkers=16, seed=1, nuisance="profile")
    start = prepare(fit.problem, trial_names=names, std=fit.std, options=options)
    old = eqx.tree_at(lambda p: p.gap_scale, start.posterior, jnp.ones_like(start.posterior.noise))
    log_prob = _mcmc.sharded_log_prob(old, 8)
    start = dataclasses.replace(start, posterior=old, log_prob=log_prob)
    chain = _mcmc.run_chain(log_prob, start.initial, names=start.coordinates, steps=120, seed=1)
    with pytest.raises(PosteriorError, match="drifted to a worse fit"):
        checked(start, chain, fit.std)
