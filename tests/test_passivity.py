"""Colgate-Schenkel passivity: the closed form, the general frequency test, delay, quantisation."""

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tune


@settings(max_examples=50, deadline=None)
@given(
    b=st.floats(1e-3, 10.0),
    kd=st.floats(-5.0, 5.0),
    period=st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3, 1 / 3000]),
)
def test_passivity_limit_is_exactly_colgate_schenkel(b, kd, period):
    assert float(tune.passivity_limit(b, period, kd)) == 2 * (b - abs(kd)) / period


@pytest.mark.parametrize("kp, kd", [(100.0, 0.0), (800.0, 0.1), (300.0, -0.2), (0.0, 0.3)])
def test_frequency_test_reduces_to_kt2_plus_abs_b_for_pd(kp, kd):
    # Re{(1 - e^{-jwT}) H} / (1 - cos wT) = K T/2 - B cos wT: its maximum is K T/2 + |B|.
    period = 1e-3
    need = float(tune.required_damping(tune.pd_law(kp, kd, period), period))
    assert need == pytest.approx(kp * period / 2 + abs(kd), rel=1e-6, abs=1e-9)


def test_is_passive_switches_at_the_limit():
    b, period, kd = 0.4169, 1e-3, 0.1
    limit = float(tune.passivity_limit(b, period, kd))
    assert tune.is_passive(0.999 * limit, kd, b, period)
    assert not tune.is_passive(1.001 * limit, kd, b, period)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_delay_limit_exact_without_damping_gain_and_conservative_with(d):
    period, b, kp = 1e-3, 0.5, 100.0
    # B = 0: the exact test gives K (T/2 + T_d), the closed form is exact.
    need = float(tune.required_damping(tune.pd_law(kp, 0.0, period, d), period))
    assert need == pytest.approx(kp * (period / 2 + d * period), rel=1e-6)
    limit = float(tune.passivity_limit(b, period, 0.0, delay=d * period))
    assert limit == pytest.approx(b / (period / 2 + d * period), rel=1e-12)
    # B > 0: the closed form's K is below the exact test's (it never calls active gains passive).
    kd = 0.2
    k = float(tune.passivity_limit(b, period, kd, delay=d * period))
    assert tune.is_passive(0.999 * k, kd, b, period, delay_samples=d)


def test_quantisation_bound_caps_the_stiffness():
    b, period, coulomb, step = 2.0, 1e-3, 0.05, 1e-3
    limit = float(tune.passivity_limit(b, period, quantisation=step, coulomb=coulomb))
    assert limit == pytest.approx(2 * coulomb / step)  # 100 < 2 b / T = 4000
    assert not tune.is_passive(150.0, 0.0, b, period, quantisation=step, coulomb=coulomb)
    assert tune.is_passive(90.0, 0.0, b, period, quantisation=step, coulomb=coulomb)


def test_margin_is_linear_and_vectorised():
    kp = jnp.array([0.0, 100.0, 200.0])
    m = tune.passivity_margin(kp, 0.1, 0.5, 1e-3)
    np.testing.assert_allclose(np.asarray(m), 0.5 - 0.1 - np.asarray(kp) * 5e-4, rtol=1e-14)
