"""Coupled stability: exact ZOH plant, roots of 1 + C L, limits, margins, and the simulator agrees."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

import diffsim
import tune


@pytest.mark.parametrize("kh, bh", [(0.0, 0.0), (1000.0, 0.0), (100.0, 0.5)])
def test_discrete_plant_matches_scipy_zoh(kh, bh):
    inertia, damping, period = 0.0696, 0.4169, 1e-3
    (n1, n0), (a1, a0) = tune.discrete_plant(inertia, damping, period, kh, bh)
    num, den, _ = signal.cont2discrete(([1.0], [inertia, damping + bh, kh]), period, "zoh")
    num = np.trim_zeros(np.ravel(num), "f")
    np.testing.assert_allclose([1.0, float(a1), float(a0)], den, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose([float(n1), float(n0)], num, rtol=1e-8, atol=1e-18)


def test_the_plants_exponential_is_scipys_over_every_scale_a_joint_gives():
    # The augmented [q, dq, u] matrix times T for inertias 1 g..10 kg m^2, dampings 1e-3..10,
    # human springs 1e-2..1e4 and ticks 0.1..10 ms: norms from 1e-4 to 1e5 (0 to 18 squarings).
    from scipy.linalg import expm as scipy_expm

    from tune._stability import expm

    rng = np.random.default_rng(0)
    ours = jax.jit(expm)
    for _ in range(200):
        i, c, k, t = (10 ** rng.uniform(lo, hi) for lo, hi in ((-3, 1), (-3, 1), (-2, 4), (-4, -2)))
        a = np.array([[0.0, 1.0, 0.0], [-k / i, -c / i, 1 / i], [0.0, 0.0, 0.0]]) * t
        want = scipy_expm(a)
        row = np.max(np.abs(want), axis=1, keepdims=True)  # e^a's rows differ by 1e6
        np.testing.assert_array_less(np.abs(np.asarray(ours(a)) - want) / row, 1e-10)


@pytest.mark.parametrize("kd", [0.0, 0.4])
@pytest.mark.parametrize("d", [0, 1])
def test_stability_limit_agrees_with_hulin_for_small_inertia(kd, d):
    # K < (b + B) / (T/2 + t_d) for a small mass and a human stiffness going to zero.
    inertia, damping, period = 0.04, 0.8, 1e-3
    limit = float(
        tune.stability_limit(kd, inertia, damping, period, human_stiffness=1e-6, delay_samples=d)
    )
    hulin = (damping + kd) / (period / 2 + d * period)
    assert limit == pytest.approx(hulin, rel=0.03)


def _decay_ratio(kp, kd, delay, inertia=0.04, damping=0.8, period=1e-3):
    joint = diffsim.Joint(inertia=inertia, damping=damping, drive=diffsim.Drive(delay=delay))
    inputs = diffsim.trial_inputs(period, length=3000, initial_position=0.01)
    traj = diffsim.simulate(joint, diffsim.controllers.PD(kp, kd), inputs, substeps=40)
    q = np.asarray(traj.position)
    return np.max(np.abs(q[-500:])) / np.max(np.abs(q[:500]))


@pytest.mark.parametrize("kd, d", [(0.0, 0), (0.4, 1)])
@pytest.mark.parametrize("factor", [0.95, 1.05])
def test_simulator_goes_unstable_where_the_roots_say(kd, d, factor):
    # Across 2500 ticks the simulated envelope shrinks below / grows above the roots' limit,
    # at a rate within a factor of three of the predicted |z|max^2500.
    limit = float(tune.stability_limit(kd, 0.04, 0.8, 1e-3, delay_samples=d))
    kp = factor * limit
    ratio = _decay_ratio(kp, kd, d)
    predicted = float(tune.spectral_radius(kp, kd, 0.04, 0.8, 1e-3, delay_samples=d)) ** 2500
    assert (ratio > 1) == (factor > 1)
    assert 1 / 3 < np.log(ratio) / np.log(predicted) < 3.0


def test_region_vmap_equals_loop_and_boundary_is_the_limit():
    kp = jnp.linspace(10.0, 3000.0, 7)
    kd = jnp.array([0.0, 0.2, 0.5])
    args = (0.0696, 0.4169, 1e-3)
    grid = tune.stability_region(kp, kd, *args, human_stiffness=1000.0)
    loop = [
        [float(tune.spectral_radius(p, d, *args, human_stiffness=1000.0)) for p in kp] for d in kd
    ]
    np.testing.assert_allclose(np.asarray(grid), loop, rtol=1e-12)
    limit = float(tune.stability_limit(0.2, *args, human_stiffness=1000.0))
    assert float(tune.spectral_radius(limit * 0.999, 0.2, *args, human_stiffness=1000.0)) < 1
    assert float(tune.spectral_radius(limit * 1.001, 0.2, *args, human_stiffness=1000.0)) > 1


def test_gain_margin_puts_the_loop_on_the_unit_circle():
    kp, kd, args = 300.0, 0.1, (0.0696, 0.4169, 1e-3)
    m = tune.margins(kp, kd, *args, human_stiffness=1000.0)
    assert m["spectral_radius"] < 1 and m["gain_margin"] > 1
    gm = m["gain_margin"]
    edge = float(tune.spectral_radius(gm * kp, gm * kd, *args, human_stiffness=1000.0))
    assert edge == pytest.approx(1.0, abs=1e-9)
    assert m["gain_margin_db"] == pytest.approx(20 * np.log10(gm))
    assert 0 < m["phase_margin_deg"] <= 180


def test_passive_gains_are_stable_for_every_human_stiffness():
    # Passivity implies coupled stability with any passive human (here springs).
    b, period = 0.4169, 1e-3
    kd = 0.1
    kp = 0.95 * float(tune.passivity_limit(b, period, kd))
    radii = jax.vmap(
        lambda kh: tune.spectral_radius(kp, kd, 0.0696, b, period, human_stiffness=kh)
    )(jnp.logspace(0, 5, 21))
    assert float(jnp.max(radii)) < 1.0
