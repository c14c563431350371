"""Model selection, identifiability warnings and fit metrics."""

import math

import numpy as np
import pytest

from identify import fit_metrics, fit_percent, information_criteria, ljung_box
from identify._selection import choose, identifiability_warnings


def test_information_criteria_match_their_formulas():
    c = information_criteria(rss=50.0, n=100, k=3)
    assert c["aic"] == pytest.approx(100 * math.log(0.5) + 6)
    assert c["bic"] == pytest.approx(100 * math.log(0.5) + 3 * math.log(100))


def test_bic_prefers_the_smaller_model_when_the_extra_term_buys_little():
    small = information_criteria(rss=100.0, n=10000, k=4)
    large = information_criteria(rss=99.9, n=10000, k=6)  # 0.1 % less RSS for two more terms
    assert choose({"coulomb": small, "stribeck": large}) == "coulomb"
    better = information_criteria(rss=90.0, n=10000, k=6)
    assert choose({"coulomb": small, "stribeck": better}) == "stribeck"


def test_warns_naming_the_correlated_pair():
    names = ("inertia", "damping", "coulomb")
    correlation = np.array([[1.0, 0.2, 0.1], [0.2, 1.0, -0.97], [0.1, -0.97, 1.0]])
    warnings = identifiability_warnings(names, correlation, np.eye(3))
    assert len(warnings) == 1
    assert "damping and coulomb" in warnings[0]


def test_warns_of_an_ill_conditioned_fisher_information():
    fisher = np.array([[1.0, 1.0 - 1e-10], [1.0 - 1e-10, 1.0]]) * 1e6
    warnings = identifiability_warnings(("a", "b"), np.eye(2), fisher)
    assert any("ill-conditioned" in w for w in warnings)
    assert identifiability_warnings(("a", "b"), np.eye(2), np.diag([1e6, 1e-6])) == []


def test_fit_percent_is_100_for_a_perfect_fit_and_0_for_the_mean():
    y = np.sin(np.linspace(0, 10, 500))
    assert fit_percent(y, y) == pytest.approx(100.0)
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0)
    m = fit_metrics(y, y + 0.01, noise=0.01)
    assert m["rmse"] == pytest.approx(0.01)
    assert m["relative_error_percent"] == pytest.approx(100 * 0.01 / np.sqrt(np.mean(y**2)))


def test_ljung_box_accepts_white_noise_and_rejects_an_ar1_process():
    rng = np.random.default_rng(0)
    white = rng.standard_normal(5000)
    p_values = [ljung_box(rng.standard_normal(2000))[1] for _ in range(200)]
    # Under whiteness the p-value is uniform: about 5 % below 0.05.
    assert 0.01 < np.mean(np.array(p_values) < 0.05) < 0.1
    ar = np.zeros(5000)
    for k in range(1, 5000):
        ar[k] = 0.5 * ar[k - 1] + white[k]
    assert ljung_box(ar)[1] < 1e-10
