"""Priors: densities equal scipy's, defaults are broad and physical, TOML overrides are checked."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from diffsim import InputError
from identify.bayes._priors import (
    Likelihood,
    PriorSpec,
    default_prior,
    default_priors,
    merge_priors,
    prior,
    read_priors,
)

REFERENCE = [
    (PriorSpec("uniform", -1.0, 3.0), scipy.stats.uniform(-1.0, 4.0), [-0.5, 0.0, 2.9]),
    (PriorSpec("log-uniform", 1e-3, 10.0), scipy.stats.loguniform(1e-3, 10.0), [2e-3, 0.5, 9.0]),
    (PriorSpec("normal", 0.3, 0.2), scipy.stats.norm(0.3, 0.2), [-1.0, 0.3, 0.9]),
    (PriorSpec("log-normal", 0.07, 0.5), scipy.stats.lognorm(0.5, scale=0.07), [0.01, 0.07, 0.3]),
    (PriorSpec("half-normal", 2.0), scipy.stats.halfnorm(scale=2.0), [0.0, 1.0, 7.0]),
]


@pytest.mark.parametrize("spec, reference, points", REFERENCE)
def test_log_density_equals_scipy(spec, reference, points):
    density = prior([spec])
    for p in points:
        assert float(density(jnp.array([p]))) == pytest.approx(reference.logpdf(p), rel=1e-10)


@pytest.mark.parametrize(
    "spec, outside",
    [
        (PriorSpec("uniform", 0.0, 1.0), [-1e-9, 1.0 + 1e-9]),
        (PriorSpec("log-uniform", 1.0, 2.0), [0.5, 0.0, -1.0]),
        (PriorSpec("log-normal", 1.0, 1.0), [0.0, -1.0]),
        (PriorSpec("half-normal", 1.0), [-1e-9]),
    ],
)
def test_zero_outside_the_support(spec, outside):
    for p in outside:
        assert float(prior([spec])(jnp.array([p]))) == -math.inf
        assert not spec.contains(p)


def test_joint_density_is_the_sum():
    specs = [s for s, _, _ in REFERENCE]
    values = [pts[1] for _, _, pts in REFERENCE]
    expected = sum(r.logpdf(v) for (_, r, _), v in zip(REFERENCE, values, strict=True))
    assert float(prior(specs)(jnp.array(values))) == pytest.approx(expected, rel=1e-12)


def test_defaults_are_broad_and_physical():
    inertia = default_prior("inertia", 0.07, 0.001)
    assert inertia.distribution == "log-uniform"
    assert inertia.a == pytest.approx(7e-5) and inertia.b == pytest.approx(70.0)
    damping = default_prior("damping", 0.2, 0.05)
    assert damping.distribution == "uniform" and damping.a == 0.0 and damping.b >= 200.0
    offset = default_prior("offset", -0.1, 0.01)
    assert offset.a < -0.1 * 100 and offset.b > 0.1 * 100
    assert default_prior("gravity_angle", 0.1, 0.01) == PriorSpec("uniform", -math.pi, math.pi)
    assert default_prior("noise_std.chirp", 1e-3, 0.0).distribution == "log-uniform"
    assert default_prior("coulomb", 0.3, 0.1, bounds=(0.1, 0.5)) == PriorSpec("uniform", 0.1, 0.5)
    # A zero least-squares value still gets a proper, non-degenerate prior.
    zero = default_prior("coulomb", 0.0, 0.0)
    assert zero.b > zero.a


GOOD = """
[likelihood]
noise = "student-t"
dof = 4

[inertia]
distribution = "log-normal"
median = 0.07
sigma = 0.5

[noise_std]
distribution = "log-uniform"
low = 1e-6
high = 1.0
"""


def _defaults():
    names = ("inertia", "damping", "noise_std.chirp", "noise_std.swing")
    values = {"inertia": 0.08, "damping": 0.2, "noise_std.chirp": 1e-3, "noise_std.swing": 2e-3}
    return default_priors(names, values), values


def test_toml_overrides_and_likelihood(tmp_path):
    path = tmp_path / "priors.toml"
    path.write_text(GOOD)
    overrides, likelihood = read_priors(path)
    assert likelihood == Likelihood("student-t", 4.0, "autocorrelated")
    assert likelihood.as_dict()["residuals"] == "autocorrelated"
    path.write_text("[likelihood]\nresiduals = 'white'\n")
    assert read_priors(path)[1] == Likelihood("gaussian", 5.0, "white")
    path.write_text(GOOD)
    defaults, values = _defaults()
    merged = merge_priors(defaults, overrides, values, path=path)
    assert merged["inertia"] == PriorSpec("log-normal", 0.07, 0.5)
    assert merged["damping"] == defaults["damping"]
    # [noise_std] sets every channel's noise prior.
    assert (
        merged["noise_std.chirp"]
        == merged["noise_std.swing"]
        == PriorSpec("log-uniform", 1e-6, 1.0)
    )


@pytest.mark.parametrize(
    "text, words",
    [
        ("[inertia]\ndistribution = 'gamma'\n", ["[inertia]", "gamma"]),
        ("[inertia]\ndistribution = 'uniform'\nlow = 2.0\nhigh = 1.0\n", ["[inertia]", "below"]),
        ("[inertia]\ndistribution = 'log-uniform'\nlow = 0.0\nhigh = 1.0\n", ["low > 0"]),
        ("[inertia]\ndistribution = 'normal'\nmean = 1.0\n", ["std", "not a finite number"]),
        ("[inertia]\ndistribution = 'normal'\nmean = 1.0\nstd = -1.0\n", ["spread"]),
        (
            "[inertia]\ndistribution = 'normal'\nmean = 1.0\nstd = 1.0\nsigma = 2\n",
            ["unknown keys"],
        ),
        ("[likelihood]\nnoise = 'cauchy'\n", ["[likelihood]", "cauchy"]),
        ("[likelihood]\nnoise = 'student-t'\ndof = 0\n", ["dof"]),
        ("[likelihood]\nresiduals = 'pink'\n", ["[likelihood]", "residuals", "pink"]),
        ("inertia = 3\n", ["[inertia]", "table"]),
        ("[inertia\n", ["not valid TOML"]),
    ],
)
def test_bad_files_are_refused_naming_file_and_entry(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as e:
        read_priors(path)
    message = str(e.value)
    assert str(path) in message
    for w in words:
        assert w in message


def test_unknown_name_and_excluded_optimum_are_refused(tmp_path):
    defaults, values = _defaults()
    path = tmp_path / "p.toml"
    with pytest.raises(InputError, match=r"\[coulomb\] is not a sampled parameter"):
        merge_priors(defaults, {"coulomb": PriorSpec("uniform", 0, 1)}, values, path=path)
    with pytest.raises(InputError, match="excludes the least-squares value inertia = 0.08"):
        merge_priors(defaults, {"inertia": PriorSpec("uniform", 1.0, 2.0)}, values, path=path)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_priors(tmp_path / "none.toml")


def test_prior_is_a_pytree_that_does_not_recompile():
    import jax

    traces = []

    @jax.jit
    def f(p, x):
        traces.append(1)
        return p(x)

    x = jnp.array([0.5])
    f(prior([PriorSpec("normal", 0.0, 1.0)]), x)
    f(prior([PriorSpec("normal", 1.0, 2.0)]), x)
    assert len(traces) == 1
    assert np.isfinite(float(f(prior([PriorSpec("normal", 1.0, 2.0)]), x)))
