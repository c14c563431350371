"""The plant integrator against closed forms, a tight ODE solver and its own order."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import diffsim as ds
from diffsim.controllers import Playback


def run(joint, inputs, substeps):
    return jax.jit(ds.simulate, static_argnames="substeps")(
        joint, Playback(), inputs, substeps=substeps
    )


def test_small_angle_damped_pendulum_matches_closed_form():
    J, b, mgl, q0 = 0.07, 0.05, 2.0, 0.01
    joint = ds.Joint(inertia=J, damping=b, gravity=mgl)
    tr = run(joint, ds.free_swing(duration=3.0, initial_position=q0), substeps=20)
    wn = np.sqrt(mgl / J)
    zeta = b / (2 * np.sqrt(J * mgl))
    wd = wn * np.sqrt(1 - zeta**2)
    t = np.asarray(tr.time)
    exact = q0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    assert np.max(np.abs(tr.position - exact)) < 2e-3 * q0


def test_torque_step_on_inertia_and_damper_is_exponential():
    J, b, u = 0.07, 0.4, 1.5
    joint = ds.Joint(inertia=J, damping=b)
    inputs = ds.trial_inputs(1e-3, torque=jnp.full(2000, u))
    tr = run(joint, inputs, substeps=10)
    t = np.asarray(tr.time)
    exact = u / b * (1 - np.exp(-b * t / J))
    np.testing.assert_allclose(tr.velocity, exact, atol=2e-3 * u / b)


def _reference_pendulum(joint_args, q0, t):
    J, b, mgl = joint_args
    sol = solve_ivp(
        lambda _, y: [y[1], (-b * y[1] - mgl * np.sin(y[0])) / J],
        (t[0], t[-1]),
        [q0, 0.0],
        t_eval=t,
        rtol=1e-12,
        atol=1e-12,
        method="DOP853",
    )
    return sol.y[0]


def test_large_swing_matches_solve_ivp():
    args = (0.07, 0.02, 2.0)
    joint = ds.Joint(inertia=args[0], damping=args[1], gravity=args[2])
    tr = run(joint, ds.free_swing(duration=2.0, initial_position=2.5), substeps=100)
    ref = _reference_pendulum(args, 2.5, np.asarray(tr.time))
    assert np.max(np.abs(tr.position - ref)) < 5e-3


def test_first_order_convergence():
    args = (0.07, 0.02, 2.0)
    joint = ds.Joint(inertia=args[0], damping=args[1], gravity=args[2])
    inputs = ds.free_swing(duration=1.0, initial_position=1.0)
    ref = _reference_pendulum(args, 1.0, np.asarray(inputs.time))
    errors = [np.max(np.abs(run(joint, inputs, s).position - ref)) for s in (4, 8, 16, 32)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 0.85) & (orders < 1.15)), orders


def test_energy_error_bounded_and_shrinks_with_step():
    J, mgl = 0.07, 2.0
    joint = ds.Joint(inertia=J, gravity=mgl)
    inputs = ds.free_swing(duration=20.0, initial_position=1.0)

    def drift(substeps):
        tr = run(joint, inputs, substeps)
        energy = 0.5 * J * tr.velocity**2 + mgl * (1 - jnp.cos(tr.position))
        e0 = mgl * (1 - np.cos(1.0))
        error = np.abs(np.asarray(energy) - e0)
        return error[: len(error) // 2].max(), error.max()

    (first_half, whole), (_, finer) = drift(5), drift(10)
    assert whole < 1.3 * first_half  # bounded: no secular growth (symplectic update)
    assert 1.7 < whole / finer < 2.3  # shrinks like h


def test_static_friction_holds_below_breakaway():
    joint = ds.Joint(inertia=0.07, damping=0.1, coulomb=0.3, static=0.5, friction="stribeck")
    inputs = ds.trial_inputs(1e-3, torque=jnp.full(5000, 0.3))
    tr = run(joint, inputs, substeps=10)
    assert np.max(np.abs(tr.position)) < 1e-3


@pytest.mark.parametrize(("friction", "velocity"), [("viscous", 0.0), ("coulomb", -0.02)])
def test_gradient_with_respect_to_the_initial_velocity_matches_finite_differences(
    friction, velocity
):
    # A pendulum released at v0: at v0 = 0 exactly, and through a located reversal.
    joint = ds.Joint(inertia=1.0, damping=0.3, coulomb=0.1, gravity=4.0, friction=friction)
    inputs = ds.free_swing(duration=0.5, rate=100.0, initial_position=1.0)

    def final(v0):
        start = dataclasses.replace(inputs, initial_velocity=v0)
        return ds.simulate(joint, Playback(), start, substeps=2).position[-1]

    eps = 1e-6
    fd = (final(velocity + eps) - final(velocity - eps)) / (2 * eps)
    assert float(jax.grad(final)(jnp.asarray(velocity))) == pytest.approx(float(fd), rel=1e-6)
    assert abs(float(fd)) > 0.1


def test_reversal_is_located_within_the_step():
    # A joint sliding at v0 > 0 against a steady push u < -F reverses at t1 = J v0 / (F - u)
    # and slides back at (u + F) / J: velocity piecewise linear, which the integrator must
    # reproduce wherever within a step t1 falls. Applying a whole step of friction against
    # the end velocity instead errs by up to 2 F h / J (8.6e-3 rad/s here) as t1 sweeps the
    # step: a sawtooth in the trajectory as a function of v0 or of the friction.
    J, F, u, h, steps = 0.07, 0.3, -1.0, 1e-3, 10
    joint = ds.Joint(inertia=J, damping=0.0, coulomb=F, friction="coulomb")
    t = steps * h
    for v0 in np.linspace(1e-4, 0.9 * (F - u) * h / J * steps, 41):
        state = ds.JointState(jnp.array(0.0), jnp.asarray(v0), jnp.array(0.0))
        for _ in range(steps):
            state = ds.substep(joint, state, jnp.asarray(u), h)
        t1 = J * v0 / (F - u)
        assert float(state.velocity) == pytest.approx((u + F) / J * (t - t1), abs=1e-12)


@pytest.mark.parametrize("friction", ["coulomb", "stribeck", "lugre"])
def test_slides_above_breakaway_as_coulomb_plus_viscous_predict(friction):
    J, b, fc, load = 0.07, 0.2, 0.3, 0.8
    joint = ds.Joint(
        inertia=J,
        damping=b,
        coulomb=fc,
        static=0.5,
        stribeck_velocity=0.02,
        bristle_stiffness=1e4,
        bristle_damping=2.0,
        friction=friction,
    )
    inputs = ds.trial_inputs(1e-3, torque=jnp.full(3000, load))
    tr = run(joint, inputs, substeps=10)
    t = np.asarray(tr.time)
    # Once well past the Stribeck velocity: J dv/dt = load - fc - b v.
    late = t > 0.5
    terminal = (load - fc) / b
    t0 = t[late][0]
    v0 = float(tr.velocity[late][0])
    predicted = terminal + (v0 - terminal) * np.exp(-b * (t[late] - t0) / J)
    np.testing.assert_allclose(tr.velocity[late], predicted, atol=5e-3 * terminal)


@pytest.mark.parametrize("friction", ["coulomb", "stribeck", "lugre"])
@pytest.mark.parametrize("velocity", [0.0, 1e-9, -1e-6, 1e-3])
def test_gradients_finite_at_and_near_zero_velocity(friction, velocity):
    def final(p):
        joint = ds.Joint(
            inertia=p[0],
            damping=p[1],
            coulomb=p[2],
            static=p[3],
            stribeck_velocity=p[4],
            friction=friction,
        )
        state = ds.JointState(jnp.array(0.0), jnp.asarray(velocity), jnp.array(0.0))
        for _ in range(3):
            state = ds.substep(joint, state, p[5], 1e-3)
        return state.position + state.velocity

    p = jnp.array([0.07, 0.2, 0.3, 0.5, 0.02, 0.4])
    g = jax.grad(final)(p)
    assert np.all(np.isfinite(g))


def _gpu_variants():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_variants.py"
    spec = importlib.util.spec_from_file_location("gpu_variants", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("friction", ["viscous", "coulomb", "stribeck", "lugre"])
def test_located_step_equals_its_earlier_formulation_in_value_and_gradient(friction):
    # The step was rewritten for fewer operations (the plain proximal step plus a reversing
    # branch); its formulation of 1ecfa0e (three tests on S, the joint at rest a third branch)
    # is the reference, over states that slide, stick, start from rest and reverse.
    previous = _gpu_variants().previous_substep
    velocities = jnp.array([0.0, 1e-9, -1e-9, 1e-4, -1e-4, 3e-3, -3e-3, 0.05, -0.3])
    torques = jnp.linspace(-1.2, 1.2, 25)
    v, u = (a.ravel() for a in jnp.meshgrid(velocities, torques))
    h = 1e-3

    def next_velocity(step, p, v, u):
        joint = ds.Joint(
            inertia=p[0],
            damping=p[1],
            coulomb=p[2],
            static=p[3],
            stribeck_velocity=0.02,
            offset=p[4],
            drive=ds.Drive(gear_ratio=10.0, motor_coulomb=0.01),  # F > 0 for every model
            friction=friction,
        )
        state = ds.JointState(jnp.array(0.1), v, jnp.array(1e-5))
        return step(joint, state, u, h).velocity

    def values_and_gradients(step):
        f = jax.value_and_grad(functools.partial(next_velocity, step), argnums=(0, 1))
        return jax.vmap(f, in_axes=(None, 0, 0))(jnp.array([0.05, 0.1, 0.3, 0.45, 0.02]), v, u)

    ours, theirs = values_and_gradients(ds.substep), values_and_gradients(previous)
    np.testing.assert_allclose(ours[0], theirs[0], rtol=1e-12, atol=1e-15)
    for mine, reference in zip(ours[1], theirs[1], strict=True):
        np.testing.assert_allclose(mine, reference, rtol=1e-9, atol=1e-12)
    # The grid reaches every branch: sliding on, stopping (v_next == 0), reversing.
    stopped = np.asarray(theirs[0]) == 0
    reversed_ = np.asarray(v * theirs[0]) < 0
    assert stopped.any() and reversed_.any() and (~stopped & ~reversed_).any()
