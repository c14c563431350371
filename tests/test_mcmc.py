"""MCMC: known posteriors recovered, diagnostics of known chains, resume equals one run, and the
calibration of credible intervals on a small damped pendulum (fast here; 20 seeds: slow)."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from diffsim import InputError
from identify._parameters import parameterise
from identify.bayes import _mcmc
from identify.bayes._log_posterior import (
    LogPosterior,
    _log_noise_density,
    batch_function,
    log_posterior,
)
from identify.bayes._options import SamplerOptions
from identify.bayes._priors import Likelihood, PriorSpec, prior

from ._monte_carlo import coverage_bounds, mean_tolerance, median_tolerance, std_tolerance

# -- a correlated Gaussian through the sampler ------------------------------------------------

MEAN = np.array([1.0, -2.0, 0.5])
STD = np.array([0.1, 2.0, 0.01])
COV = np.diag(STD) @ np.array([[1, 0.8, 0], [0.8, 1, 0], [0, 0, 1]]) @ np.diag(STD)
_PRECISION = jnp.asarray(np.linalg.inv(COV))
_GAUSS = jax.jit(jax.vmap(lambda x: -0.5 * (x - MEAN) @ _PRECISION @ (x - MEAN)))


def gaussian(thetas):
    return np.asarray(_GAUSS(jnp.asarray(thetas)))


def _start(walkers=32, seed=0):
    return MEAN + 1e-3 * np.random.default_rng(seed).standard_normal((walkers, 3))


def test_gaussian_posterior_mean_and_std_within_their_monte_carlo_error():
    chain = _mcmc.run_chain(gaussian, _start(), names=["a", "b", "c"], steps=3000, seed=1)
    samples = chain.samples()
    assert np.all(np.abs(samples.mean(0) - MEAN) < mean_tolerance(STD, chain.ess))
    assert np.all(np.abs(samples.std(0) - STD) < std_tolerance(STD, chain.ess))
    assert 0.2 < chain.acceptance.mean() < 0.8
    assert not chain.warnings and chain.converged


def test_autocorrelation_time_of_ar1_chains():
    phi, steps, walkers = 0.9, 20000, 8
    rng = np.random.default_rng(3)
    x = np.zeros((steps, walkers, 1))
    for t in range(1, steps):
        x[t] = phi * x[t - 1] + rng.standard_normal((walkers, 1))
    tau = _mcmc.autocorrelation_time(x)
    assert tau[0] == pytest.approx((1 + phi) / (1 - phi), rel=0.15)
    tau, burn, thin, ess, warnings = _mcmc.diagnose(x, np.full(walkers, 0.3 * steps), ["x"])
    assert burn == math.ceil(2 * tau[0]) and thin == int(tau[0] / 2)
    assert ess[0] == pytest.approx(walkers * (steps - burn) / tau[0])
    assert not warnings
    short = _mcmc.diagnose(x[:500], np.full(walkers, 150.0), ["x"])[-1]
    assert len(short) == 1 and "shorter than 50 autocorrelation times" in short[0]


def test_steps_auto_runs_until_50_tau():
    chain = _mcmc.run_chain(gaussian, _start(), names=list("abc"), steps="auto", seed=2)
    assert chain.converged and chain.steps >= 50 * chain.tau.max()
    assert chain.steps % 500 == 0 and not chain.warnings


def test_resume_continues_the_same_chain(tmp_path):
    whole = _mcmc.run_chain(gaussian, _start(), names=list("abc"), steps=300, seed=5)
    path = tmp_path / "ckpt.npz"
    first = _mcmc.run_chain(
        gaussian,
        _start(),
        names=list("abc"),
        steps=120,
        seed=5,
        checkpoint=path,
        checkpoint_every=40,
    )
    assert first.steps == 120
    resumed = _mcmc.run_chain(
        gaussian,
        _start(seed=9),
        names=list("abc"),
        steps=300,
        seed=99,
        checkpoint=path,
        resume=True,
    )
    assert resumed.resumed_from == 120
    np.testing.assert_array_equal(resumed.chain, whole.chain)
    np.testing.assert_array_equal(resumed.log_prob, whole.log_prob)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_ctrl_c_keeps_what_was_sampled(tmp_path):
    path = tmp_path / "ckpt.npz"
    rows = {"n": 0}

    def interrupted(thetas):
        if rows["n"] == 32 * (1 + 77):  # the start, then 77 steps of every walker
            raise KeyboardInterrupt
        rows["n"] += len(thetas)
        return gaussian(thetas)

    with pytest.raises(KeyboardInterrupt):
        _mcmc.run_chain(
            interrupted,
            _start(),
            names=list("abc"),
            steps=200,
            seed=4,
            checkpoint=path,
            say=lambda m: None,
        )
    with np.load(path) as f:
        assert f["chain"].shape[0] == 77  # every completed step, not only the last multiple of 100
    resumed = _mcmc.run_chain(
        gaussian,
        _start(),
        names=list("abc"),
        steps=200,
        seed=4,
        checkpoint=path,
        resume=True,
        say=lambda m: None,
    )
    whole = _mcmc.run_chain(gaussian, _start(), names=list("abc"), steps=200, seed=4)
    np.testing.assert_array_equal(resumed.chain, whole.chain)


def test_resume_refuses_another_problem(tmp_path):
    path = tmp_path / "ckpt.npz"
    _mcmc.run_chain(gaussian, _start(), names=list("abc"), steps=10, checkpoint=path)
    with pytest.raises(InputError, match="another problem"):
        _mcmc.run_chain(
            gaussian, _start(walkers=16), names=list("abc"), steps=20, checkpoint=path, resume=True
        )
    with pytest.raises(InputError, match="no checkpoint"):
        _mcmc.run_chain(
            gaussian,
            _start(),
            names=list("abc"),
            steps=20,
            checkpoint=tmp_path / "none.npz",
            resume=True,
        )


# -- the log-posterior: Jacobians, noise scales, Student-t, vmap -------------------------------


class Line(eqx.Module):
    """y = inertia t + offset (a linear model through the real parameter transforms)."""

    t: jax.Array
    y: jax.Array
    noise: float

    def __call__(self, values, z):
        predicted = values["inertia"] * self.t + values["offset"]
        return (predicted - self.y) / self.noise, jnp.zeros(0)

    def channels(self):
        n = self.t.shape[0]
        return np.zeros(n, dtype=int), np.ones(n), np.array([self.noise])


def line_posterior(seed=0, n=40, noise="gaussian"):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)
    y = 1.0 * t + 0.2 + 0.3 * rng.standard_normal(n)
    x = np.stack([t, np.ones(n)], 1)
    beta, rss = np.linalg.lstsq(x, y, rcond=None)[:2]
    param = parameterise(("inertia", "offset"), {"inertia": beta[0], "offset": beta[1]})
    specs = [
        PriorSpec("uniform", 0.0, 100.0),
        PriorSpec("uniform", -100.0, 100.0),
        PriorSpec("log-uniform", 1e-4, 1e2),
    ]
    model = Line(jnp.asarray(t), jnp.asarray(y), 0.1)
    posterior = log_posterior(param, model, prior(specs), Likelihood(noise), 0)
    return posterior, param, x, y, beta, float(rss[0])


def test_line_posterior_is_the_analytic_student_t():
    """Flat priors on (inertia, offset), 1/sigma on sigma: the marginal of the coefficients is a
    Student-t with n - 2 dof about least squares, scale s^2 (X^T X)^-1. The inertia is sampled
    in log coordinates, so a missing Jacobian would bias it by about -std^2/mean."""
    posterior, param, x, y, beta, rss = line_posterior()
    n = len(y)
    nu = n - 2
    scale = rss / nu * np.linalg.inv(x.T @ x)
    cov = nu / (nu - 2) * scale
    start = np.concatenate(
        [
            param.internal({"inertia": beta[0], "offset": beta[1]}),
            [math.log(math.sqrt(rss / nu) / 0.1)],
        ]
    )
    initial = start + 1e-3 * np.random.default_rng(1).standard_normal((32, 3))
    chain = _mcmc.run_chain(
        batch_function(posterior, 16), initial, names=["i", "o", "s"], steps=4000, seed=3
    )
    samples = np.asarray(jax.vmap(posterior.physical)(jnp.asarray(chain.samples())))
    std = np.sqrt(np.diag(cov))
    ess = chain.ess[:2]
    # Measured before the snooker move was mended (emcee's, issue 19): std 5.6 % narrow, where
    # these tolerances are 1.5 % (ESS about 11 000, 4 standard errors).
    assert np.all(np.abs(samples[:, :2].mean(0) - beta) < mean_tolerance(std, ess))
    kurtosis = 6.0 / (nu - 4.0)  # of a Student-t
    assert np.all(np.abs(samples[:, :2].std(0) - std) < std_tolerance(std, ess, kurtosis))
    # sigma^2 | y is scaled inverse chi-squared: its median is rss / chi2.median(nu), and the
    # density of sigma = sqrt(rss / c), c ~ chi2(nu), there is f_c(c) 2 c / sigma.
    c = scipy.stats.chi2(nu).median()
    sigma = math.sqrt(rss / c)
    density = scipy.stats.chi2(nu).pdf(c) * 2 * c / sigma
    assert abs(np.median(samples[:, 2]) - sigma) < median_tolerance(density, chain.ess[2])


def test_log_posterior_value_and_vmap():
    posterior, param, x, y, beta, rss = line_posterior()
    rng = np.random.default_rng(0)
    thetas = np.concatenate([param.internal({"inertia": beta[0], "offset": beta[1]}), [1.0]])
    thetas = thetas + 0.1 * rng.standard_normal((6, 3))
    one = np.array([float(posterior(jnp.asarray(th))) for th in thetas])
    np.testing.assert_allclose(np.asarray(posterior.batched(jnp.asarray(thetas))), one, rtol=1e-12)
    np.testing.assert_allclose(batch_function(posterior, 4)(thetas), one, rtol=1e-12)
    # By hand: Gaussian likelihood, uniform priors, log-uniform sigma, log and linear Jacobians.
    th = thetas[0]
    values = param.physical(jnp.asarray(th[:2]))
    inertia, offset = float(values["inertia"]), float(values["offset"])
    sigma = 0.1 * math.exp(th[2])
    e = inertia * x[:, 0] + offset - y
    expected = (
        np.sum(scipy.stats.norm(0, sigma).logpdf(e))
        + len(y) * math.log(0.1)
        - math.log(100)
        - math.log(200)
        - math.log(sigma)
        - math.log(math.log(1e6))
        + math.log(inertia)
        + math.log(abs(float(param.scale[1])))
        + math.log(sigma)
    )
    assert one[0] == pytest.approx(expected, rel=1e-10)


def test_student_t_density_and_outside_the_prior():
    z = jnp.linspace(-6, 6, 13)
    np.testing.assert_allclose(
        np.asarray(_log_noise_density("student-t", 4.0, z)),
        scipy.stats.t(4.0).logpdf(np.asarray(z)),
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        np.asarray(_log_noise_density("gaussian", 0.0, z)),
        scipy.stats.norm.logpdf(np.asarray(z)),
        rtol=1e-12,
    )
    posterior = line_posterior(noise="student-t")[0]
    assert isinstance(posterior, LogPosterior)
    assert float(posterior(jnp.array([0.0, 0.0, 20.0]))) == -math.inf  # sigma beyond its prior


# -- calibration on a small damped pendulum ------------------------------------------------------


def pendulum_problem(seed: int, *, duration=1.0, rate=100.0, noise=2e-3):
    """A free swing (inertia 1, damping 0.3, gravity 4) with Gaussian position noise."""
    import diffsim
    from identify._data import TrialData
    from identify.lsq._output_error import Layout, fit_output_error, trial_problem

    truth = {"damping": 0.3, "gravity": 4.0}
    joint = diffsim.replace(diffsim.Joint(friction="viscous"), inertia=1.0, **truth)
    inputs = diffsim.free_swing(duration=duration, rate=rate, initial_position=1.0)
    clean = np.asarray(
        jax.jit(diffsim.simulate, static_argnames="substeps")(
            joint, diffsim.controllers.Playback(), inputs, substeps=2
        ).position
    )
    measured = clean + noise * np.random.default_rng(seed).standard_normal(clean.size)
    data = TrialData("swing", "free_swing", "rotary", 1 / rate, measured, gravity=True)
    problem = trial_problem(
        data,
        noise=noise,
        states=(measured, np.gradient(measured, 1 / rate)),
        initial=(measured[0], 0.0),
        segment_ticks=None,
    )
    param = parameterise(
        ("inertia", "damping", "gravity", "gravity_angle"),
        {"inertia": 1.0, "damping": 0.5, "gravity": 3.0, "gravity_angle": 0.0},
        always_fixed={"inertia": 1.0, "gravity_angle": 0.0},
    )
    layout = Layout("viscous", "rotary", 2, (problem.nuisance_size,))
    x0 = np.concatenate([param.internal({"damping": 0.5, "gravity": 3.0}), np.zeros(2)])
    fit = fit_output_error(x0, param, (problem,), layout)
    return param, problem, layout, fit.x, truth | {"noise_std.swing": noise}


def coverage(seeds, steps=1500):
    from identify.bayes._log_posterior import FitProblem
    from identify.bayes._posterior import sample_problem

    inside = []
    for seed in seeds:
        param, problem, layout, x, truth = pendulum_problem(seed)
        post = sample_problem(
            FitProblem(param, (problem,), layout, x),
            trial_names=("swing",),
            options=SamplerOptions(walkers=16, steps=steps, seed=seed, predictive_draws=16),
        )
        q = np.quantile(post.samples, (0.05, 0.95), axis=0)
        inside += [bool(q[0, i] <= truth[n] <= q[1, i]) for i, n in enumerate(post.names)]
    return np.mean(inside), len(inside)


def test_credible_intervals_are_calibrated_fast():
    fraction, cases = coverage(range(6), steps=800)
    assert cases == 18
    low, high = coverage_bounds(0.9, cases)  # 90 % intervals, 3 binomial sigma
    assert low <= fraction <= high


@pytest.mark.slow
def test_credible_intervals_are_calibrated_60_seeds():
    # Sixty seeds, not twenty: damping and gravity are correlated (0.9), so twenty seeds are
    # some thirty independent cases, and a calibrated sampler falls under 0.80 by chance.
    # Seeds 0-19 alone gave 0.78, and the least-squares 90 % intervals (Gauss-Newton, the
    # residuals' sigma) on the same data 0.775: the data, not the sampler (whose median and
    # std match the least squares' to 5 % on those seeds); seeds 20-39 gave 0.95 by the same
    # least squares.
    fraction, cases = coverage(range(60), steps=3000)
    print(f"coverage of 90 % intervals: {fraction:.3f} of {cases} cases")
    low, high = coverage_bounds(0.9, cases // 2)  # damping and gravity: one case, not two
    assert low <= fraction <= high


def test_mcmc_options_are_checked_before_any_work(tmp_path):
    from diffsim._cli._parse import parse_steps
    from identify.bayes._request import mcmc_request

    out = tmp_path / "model.json"
    assert parse_steps("auto") == "auto" and parse_steps(" 300 ") == 300
    with pytest.raises(InputError, match="steps .many.") as e:
        parse_steps("many")
    assert e.value.parameters == ("steps",)
    request = mcmc_request(out, options=SamplerOptions(steps=300))
    assert request.options.steps == 300 and SamplerOptions(steps="auto").steps == "auto"
    assert request.samples == tmp_path / "model.posterior.npz"
    assert request.checkpoint == tmp_path / "model.mcmc-checkpoint.npz"
    for bad, match in (
        ({"steps": 0}, "at least 1"),
        ({"steps": "many"}, "steps 'many'"),
        ({"walkers": 7}, "walkers 7"),
        ({"seed": -1}, "seed -1"),
        ({"thin": 0}, "thin 0"),
        ({"nuisance": "drop"}, "nuisance 'drop'"),
        ({"moves": "walk"}, "moves 'walk'"),
    ):
        with pytest.raises(InputError, match=match) as e:
            SamplerOptions(**bad)
        assert e.value.parameters == tuple(bad)  # the CLI shows it as the flag
    with pytest.raises(InputError, match="no checkpoint"):
        mcmc_request(out, resume=True)
    (tmp_path / "p.toml").write_text("[inertia]\ndistribution = 'beta'\n")
    with pytest.raises(InputError, match="beta"):
        mcmc_request(out, priors=tmp_path / "p.toml")
    request.samples.write_bytes(b"old")
    with pytest.raises(InputError, match="pass force"):
        mcmc_request(out)
    assert mcmc_request(out, force=True).force


def test_sampler_thins_as_asked_and_prints_nothing(tmp_path, capsys):
    """`SamplerOptions.thin` keeps every thin-th step after the burn-in (the chain's own
    thinning otherwise); with a checkpoint written twice and no `say`, nothing is printed."""
    from identify.bayes._log_posterior import FitProblem
    from identify.bayes._posterior import sample_problem

    param, problem, layout, x, _ = pendulum_problem(0)
    options = SamplerOptions(walkers=16, steps=200, seed=2, thin=3, predictive_draws=4)
    post = sample_problem(
        FitProblem(param, (problem,), layout, x),
        trial_names=("swing",),
        options=options,
        checkpoint=tmp_path / "chain.npz",
    )
    assert capsys.readouterr() == ("", "")
    chain = post.chain
    assert chain.thin == 3 and chain.steps == 200 and (tmp_path / "chain.npz").exists()
    kept = chain.chain[chain.burn :: 3].reshape(-1, chain.chain.shape[2])
    np.testing.assert_array_equal(post.thetas, kept)
    assert post.samples.shape == (16 * len(range(chain.burn, 200, 3)), len(post.names))


def test_held_nuisance_is_the_full_posterior_at_the_optimum():
    """Many short segments: the nuisance is held at least squares, and the log-posterior of
    the rest equals the full one with the nuisance at those values."""
    from identify.bayes._log_posterior import FitProblem
    from identify.bayes._start import prepare

    param, problem, layout, x, _ = pendulum_problem(0)
    fit = FitProblem(param, (problem,), layout, x)
    full = prepare(fit, trial_names=("swing",), options=SamplerOptions(walkers=16))
    held = prepare(fit, trial_names=("swing",), options=SamplerOptions(walkers=16, nuisance="hold"))
    assert full.theta.size == 5 and held.theta.size == 3
    assert not any(c.startswith("nuisance:") for c in held.coordinates)
    thetas = held.initial[:4]
    k = len(param.free)
    complete = np.concatenate([thetas[:, :k], np.tile(x[k:], (4, 1)), thetas[:, k:]], axis=1)
    np.testing.assert_allclose(held.log_prob(thetas), full.log_prob(complete), rtol=1e-12)


# -- nuisance profile and curvature adjustment -----------------------------------------------


def segmented_pendulum(seed=0):
    """The pendulum cut into 4 shooting segments (8 nuisance terms)."""
    import diffsim
    from identify._data import TrialData
    from identify.bayes._log_posterior import FitProblem
    from identify.lsq._output_error import Layout, fit_output_error, trial_problem

    joint = diffsim.replace(diffsim.Joint(friction="viscous"), inertia=1.0, damping=0.3)
    joint = diffsim.replace(joint, gravity=4.0)
    inputs = diffsim.free_swing(duration=1.0, rate=100.0, initial_position=1.0)
    clean = np.asarray(
        diffsim.simulate(joint, diffsim.controllers.Playback(), inputs, substeps=2).position
    )
    measured = clean + 2e-3 * np.random.default_rng(seed).standard_normal(clean.size)
    data = TrialData("swing", "free_swing", "rotary", 0.01, measured, gravity=True)
    velocity = np.gradient(measured, 0.01)
    problem = trial_problem(
        data, noise=2e-3, states=(measured, velocity), initial=(measured[0], 0.0), segment_ticks=25
    )
    param = parameterise(
        ("inertia", "damping", "gravity", "gravity_angle"),
        {"inertia": 1.0, "damping": 0.5, "gravity": 3.0, "gravity_angle": 0.0},
        always_fixed={"inertia": 1.0, "gravity_angle": 0.0},
    )
    layout = Layout("viscous", "rotary", 2, (problem.nuisance_size,))
    x0 = np.concatenate(
        [param.internal({"damping": 0.5, "gravity": 3.0}), np.zeros(problem.nuisance_size)]
    )
    fit = fit_output_error(x0, param, (problem,), layout)
    return param, FitProblem(param, (problem,), layout, fit.x)


def test_profiled_nuisance_gives_the_marginal_covariance():
    """z(x) = z* + S (x - x*): the Gauss-Newton covariance of x is the marginal one of the
    joint (x, z) posterior (the Schur complement), not the narrower conditional one."""
    from identify.bayes._log_posterior import laplace
    from identify.bayes._start import prepare

    param, fit = segmented_pendulum()
    k = len(param.free)
    full, profiled, held = (
        prepare(fit, trial_names=("swing",), options=SamplerOptions(walkers=32, nuisance=n))
        for n in ("sample", "profile", "hold")
    )
    assert full.theta.size == k + 8 + 1 and profiled.theta.size == held.theta.size == k + 1
    marginal = laplace(full.posterior, full.theta)[:k, :k]
    np.testing.assert_allclose(
        laplace(profiled.posterior, profiled.theta)[:k, :k], marginal, rtol=1e-6
    )
    conditional = laplace(held.posterior, held.theta)[:k, :k]
    assert np.all(np.diag(conditional) < 0.9 * np.diag(marginal))  # holding z narrows
    # At the optimum the profile is z* itself: the same log-posterior as holding it.
    np.testing.assert_allclose(
        profiled.log_prob(profiled.theta[None]), held.log_prob(held.theta[None]), rtol=1e-12
    )


def test_curvature_adjustment_gives_the_robust_covariance():
    from identify.bayes._log_posterior import curvature_adjustment, laplace
    from identify.bayes._start import prepare

    rng = np.random.default_rng(0)
    a, b = (m @ m.T + 0.1 * np.eye(3) for m in rng.standard_normal((2, 3, 3)))
    b = a + b  # wider than a in every direction
    c = curvature_adjustment(a, b)
    inverse = np.linalg.inv(c)
    np.testing.assert_allclose(inverse @ a @ inverse.T, b, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(curvature_adjustment(a, a), np.eye(3), atol=1e-10)
    # Never narrower than the white-noise covariance: a smaller robust one changes nothing.
    np.testing.assert_allclose(curvature_adjustment(a, 0.5 * a), np.eye(3), atol=1e-10)

    param, fit = segmented_pendulum()
    k = len(param.free)
    sampled = SamplerOptions(walkers=32, nuisance="sample")
    plain = prepare(fit, trial_names=("swing",), options=sampled)
    d = param.jacobian(fit.x[:k])
    gauss_newton = laplace(plain.posterior, plain.theta)[:k, :k] * np.outer(d, d)  # physical
    std = np.sqrt(gauss_newton.diagonal())
    robust = gauss_newton + np.array([[8.0, 2.0], [2.0, 3.0]]) * np.outer(std, std)  # wider
    adjusted = prepare(
        fit,
        trial_names=("swing",),
        options=sampled,
        covariances=(gauss_newton, robust),
    )
    covariance = laplace(adjusted.posterior, adjusted.theta)[:k, :k] * np.outer(d, d)
    np.testing.assert_allclose(covariance, robust, rtol=1e-6)
    # The prior and the optimum are untouched: the same log-posterior at the optimum.
    np.testing.assert_allclose(
        adjusted.log_prob(adjusted.theta[None]), plain.log_prob(plain.theta[None]), rtol=1e-12
    )


# -- calibration on a chirp plus a free swing (the benchmark's problem, shorter) ----------------

CHIRP_TRUTH = {"inertia": 0.05, "damping": 0.2, "coulomb": 0.1, "gravity": 0.5}


def chirp_swing(seed: int, *, chirp=2.0, swing=1.0, noise=1e-3):
    """A horizontal torque chirp and a free swing (Coulomb friction, gravity), 1 kHz,
    Gaussian position noise; the truth of every sampled quantity."""
    import diffsim

    def model(gravity):
        values = dict(CHIRP_TRUTH, gravity=gravity)
        return diffsim.parse_model(
            {
                "version": 1,
                "joint": "rotary",
                "friction": "coulomb",
                "parameters": {n: {"value": v} for n, v in values.items()},
                "sensor": {"resolution": 0.0, "noise_std": noise},
            }
        )

    options = {"duration": chirp, "amplitude": 0.5, "f0": 0.5, "f1": 10.0}
    a = diffsim.synthetic_recording(model(0.0), ["chirp"], seed=2 * seed, options=options)
    b = diffsim.synthetic_recording(
        model(CHIRP_TRUTH["gravity"]),
        ["free_swing"],
        seed=2 * seed + 1,
        options={"duration": swing, "initial_position": 1.0},
    )
    truth = CHIRP_TRUTH | {"offset": 0.0, "gravity_angle": 0.0}
    return a.trials + b.trials, truth, noise


def chirp_swing_coverage(seeds, steps=2000):
    """Coverage of the 90 % intervals; 0.25 s segments give 24 nuisance terms, profiled."""
    import identify
    from identify.bayes._posterior import sample_posterior

    inside = []
    for seed in seeds:
        trials, truth, noise = chirp_swing(seed)
        fit = identify.identify(
            trials, friction="coulomb", options=identify.FitOptions(segment_duration=0.25)
        ).chosen
        options = SamplerOptions(steps=steps, seed=seed, predictive_draws=8)
        post = sample_posterior(fit, options=options)
        assert post.nuisance == "profiled" and post.adjusted
        q = np.quantile(post.samples, (0.05, 0.95), axis=0)
        for i, n in enumerate(post.names):
            true = noise if n.startswith("noise_std.") else truth[n]
            inside.append(bool(q[0, i] <= true <= q[1, i]))
    return np.mean(inside), len(inside)


@pytest.mark.slow
def test_credible_intervals_are_calibrated_chirp_and_swing_20_seeds():
    # Measured 0.894 of 160 (16 min on two loaded cores). It was 0.68 while the integrator put
    # each friction reversal at a step's end: a washboard cost whose chains drifted between
    # rungs (tau 100-200 steps) or sat 2-4 std off.
    fraction, cases = chirp_swing_coverage(range(20))
    print(f"coverage of 90 % intervals (chirp + free swing): {fraction:.3f} of {cases} cases")
    low, high = coverage_bounds(0.9, cases // 2)  # correlated pairs (damping, Coulomb ...)
    assert low <= fraction <= high
